"""The Python module against the CLI: equal arrays on the same adapter, bad input
raised as the named exception without leaking, the GIL released while the GPU works,
and the Ray example over a local cluster.

Run from the repository root after `cargo build` (the CLI: target/debug/pano-gpu, or
PANO_GPU_CLI) and installing the wheel: `python -m pytest python/tests`.
"""

import os
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

import pano_gpu

ROOT = Path(__file__).resolve().parents[2]
ASSETS = ROOT.parent / "shared" / "assets"
WEIGHTS = ROOT / "weights"
SLICENET = WEIGHTS / "slicenet_synth_256x512.safetensors"
DPC = WEIGHTS / "dpc_synth_256x512.safetensors"
LAYOUT = WEIGHTS / "layout_synth_256x512.safetensors"
EXAMPLE = ROOT / "examples" / "synthetic_room.png"


def cli_path() -> Path:
    for candidate in [os.environ.get("PANO_GPU_CLI"), ROOT / "target/debug/pano-gpu", ROOT / "target/release/pano-gpu"]:
        if candidate and Path(candidate).is_file():
            return Path(candidate)
    pytest.fail("no pano-gpu binary: run `cargo build` first or set PANO_GPU_CLI")


def cli(*args) -> subprocess.CompletedProcess:
    run = subprocess.run([str(cli_path()), *map(str, args)], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    return run


def shared(name: str) -> Path:
    path = ASSETS / name
    if not path.is_file():
        pytest.skip(f"{path} is missing (../shared beside the clone)")
    return path


@pytest.fixture(scope="module")
def depth_net():
    return pano_gpu.Depth(SLICENET)


@pytest.fixture(scope="module")
def room(tmp_path_factory):
    """The example's scene remade by `synth`: its panorama and true depth."""
    out = tmp_path_factory.mktemp("room")
    cli("synth", "--count", 1, "--start", 3, "--seed", 2026, "--res", "256x512", "-o", out)
    return out / "room_000003.png", out / "room_000003_depth.exr"


@pytest.mark.parametrize(
    "image",
    [EXAMPLE, "pano3dlayout_apartment1.jpg", "matterport_UwV83HsGsw3_rgb16.png"],
    ids=["example", "jpeg", "png16"],
)
def test_depth_equals_the_cli(depth_net, tmp_path, image):
    image = image if isinstance(image, Path) else shared(image)
    out = tmp_path / "depth.exr"
    cli("depth", image, "--weights", SLICENET, "-o", out, "--resize-back")
    rgb = pano_gpu.read_image(image)
    got = depth_net.predict(rgb)
    assert got.dtype == np.float32 and got.shape == rgb.shape[:2]
    assert np.array_equal(got, pano_gpu.read_depth(out))
    # A list gives a list, each the same.
    many = depth_net.predict([rgb, rgb])
    assert isinstance(many, list) and all(np.array_equal(m, got) for m in many)


def test_float_input_is_the_same_panorama(depth_net):
    rgb = pano_gpu.read_image(EXAMPLE)
    assert np.array_equal(depth_net.predict(rgb), depth_net.predict(rgb.astype(np.float32) / 255))


def test_lidar_and_completion_equal_the_cli(room, tmp_path):
    image, truth = room
    lidar = tmp_path / "lidar.exr"
    cli("simulate", truth, "--lidar", "beams=32,vfov=30,step=0.2,noise=0.01", "-o", lidar)
    dense = pano_gpu.read_depth(truth)
    sparse = pano_gpu.simulate_lidar(dense, beams=32, vfov=30, step=0.2, noise=0.01)
    assert np.array_equal(sparse, pano_gpu.read_depth(lidar))
    assert (sparse > 0).mean() > 0.01
    net = pano_gpu.Complete(DPC)
    rgb = pano_gpu.read_image(image)
    for anchor, flag in [(True, []), (False, ["--no-anchor"])]:
        out = tmp_path / f"completed_{anchor}.exr"
        cli("complete", image, "--sparse", lidar, "--weights", DPC, "-o", out, "--resize-back", *flag)
        assert np.array_equal(net.predict(rgb, sparse, anchor=anchor), pano_gpu.read_depth(out))
    pure = tmp_path / "pure.exr"
    cli("complete", image, "--weights", DPC, "-o", pure, "--resize-back")
    assert np.array_equal(net.predict(rgb), pano_gpu.read_depth(pure))
    # The metrics are eval's.
    report = cli("eval", "depth", "--pred", pure, "--gt", truth, "--json").stdout
    import json

    want = json.loads(report)["files"][0]
    got = pano_gpu.eval_depth(pano_gpu.read_depth(pure), dense)
    assert got == {k: v for k, v in want.items() if k != "file"}


def test_layout_equals_the_cli(tmp_path):
    cli_obj, py_obj = tmp_path / "cli.obj", tmp_path / "py.obj"
    cli("layout", EXAMPLE, "--weights", LAYOUT, "--depth-weights", SLICENET, "-o", cli_obj)
    net = pano_gpu.Layout(LAYOUT, depth_weights=SLICENET)
    mesh = net.predict(pano_gpu.read_image(EXAMPLE))
    vertices, faces = mesh
    assert vertices.dtype == np.float32 and vertices.shape[1] == 3
    assert faces.dtype == np.int32 and faces.shape[1] == 3 and faces.max() < len(vertices)
    mesh.save(py_obj)
    assert py_obj.read_bytes() == cli_obj.read_bytes()
    with pytest.raises(FileExistsError):
        mesh.save(py_obj)
    # Fitted to a given map, as --depth.
    depth = tmp_path / "depth.exr"
    cli("depth", EXAMPLE, "--weights", SLICENET, "-o", depth)
    fitted = tmp_path / "fitted.obj"
    cli("layout", EXAMPLE, "--weights", LAYOUT, "--depth", depth, "-o", fitted)
    alone = pano_gpu.Layout(LAYOUT)
    got = alone.predict(pano_gpu.read_image(EXAMPLE), depth=pano_gpu.read_depth(depth))
    got.save(tmp_path / "fitted_py.obj")
    assert (tmp_path / "fitted_py.obj").read_bytes() == fitted.read_bytes()


def rss_bytes() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def test_bad_input_raises_the_named_exception_and_leaks_nothing(depth_net, tmp_path):
    rgb = pano_gpu.read_image(EXAMPLE)
    cases = [
        (lambda: depth_net.predict(rgb.astype(np.int64)), ValueError, "int64"),
        (lambda: depth_net.predict(rgb[..., 0]), ValueError, "H x W x 3"),
        (lambda: depth_net.predict(rgb[:, :300]), ValueError, "not a 2:1"),
        (lambda: depth_net.predict("room.png"), ValueError, "numpy array"),
    ]
    net = pano_gpu.Complete(DPC)
    sparse = np.zeros(rgb.shape[:2], np.float32)
    sparse[10, 10] = np.nan
    sparse[20, 20] = 1e10
    cases += [
        (lambda: net.predict(rgb, sparse), ValueError, "1 not finite, 1 beyond the maximum range"),
        (lambda: net.predict(rgb, sparse[:, :100]), ValueError, "registered at the same size"),
        (lambda: pano_gpu.Depth(tmp_path / "missing.safetensors"), FileNotFoundError, "missing.safetensors"),
        (lambda: pano_gpu.Depth(DPC), pano_gpu.PanoGpuError, "weights of DPC, not SliceNet"),
        (lambda: pano_gpu.eval_depth(sparse, np.full_like(sparse, 1e10)), ValueError, "no pixel holds a valid depth"),
    ]
    for call, error, text in cases:
        with pytest.raises(error, match=None) as raised:
            call()
        assert text in str(raised.value), (text, str(raised.value))
    before = rss_bytes()
    for _ in range(200):
        for call, error, _ in cases[:6]:
            with pytest.raises(error):
                call()
    grown = rss_bytes() - before
    assert grown < 32 << 20, f"RSS grew by {grown >> 20} MiB over 1200 refused calls"


def test_the_gil_is_released_while_the_gpu_works(depth_net):
    rgb = pano_gpu.read_image(EXAMPLE)
    depth_net.predict(rgb)  # pipelines compiled
    done = threading.Event()
    worker = threading.Thread(target=lambda: (depth_net.predict([rgb, rgb]), done.set()))
    ticks = 0
    worker.start()
    while not done.is_set():
        ticks += 1
    worker.join()
    # Holding the GIL through predict would leave this thread a few ticks at most.
    assert ticks > 10_000, ticks
    # Two objects on one device run at once and agree.
    other = pano_gpu.Depth(SLICENET)
    results = {}
    threads = [threading.Thread(target=lambda n=n, net=net: results.__setitem__(n, net.predict(rgb))) for n, net in [(0, depth_net), (1, other)]]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert np.array_equal(results[0], results[1])


def test_the_ray_example_equals_the_cli(tmp_path):
    ray = pytest.importorskip("ray")
    rooms = tmp_path / "rooms"
    cli("synth", "--count", 8, "--seed", 37, "--res", "256x512", "-o", rooms)
    for depth in rooms.glob("*_depth.exr"):
        depth.unlink()
    want = tmp_path / "cli"
    cli("depth", rooms, "--weights", SLICENET, "--out-dir", want, "-o", ".exr", "--resize-back")
    out = tmp_path / "ray"
    run = subprocess.run(
        [sys.executable, str(ROOT / "examples/ray_depth.py"), "depth", str(rooms), str(out),
         "--weights", str(SLICENET), "--concurrency", "2", "--batch-size", "2", "--num-cpus", "4"],
        capture_output=True, text=True,
    )
    assert run.returncode == 0, run.stderr[-4000:]
    panoramas = sorted(rooms.glob("*.png"))
    assert len(panoramas) == 8
    for png in panoramas:
        got = np.load(out / "depth" / f"{png.stem}.npy")
        assert np.array_equal(got, pano_gpu.read_depth(want / f"{png.stem}.exr")), png.stem
    import pyarrow.parquet as pq

    table = pq.read_table(out / "stats").to_pandas()
    assert sorted(Path(p).stem for p in table["path"]) == [p.stem for p in panoramas]
    assert (table["mean_m"] > 0).all()


def test_convert_equals_the_cli(tmp_path):
    checkpoint = ROOT / "tests/reference/dumps/checkpoints/dpc_tiny_dataparallel.pth"
    cli_out, py_out = tmp_path / "cli.safetensors", tmp_path / "py.safetensors"
    cli("convert", checkpoint, "-o", cli_out)
    summary = pano_gpu.convert(checkpoint, py_out)
    assert py_out.read_bytes() == cli_out.read_bytes()
    assert summary["tensors"] > 0 and "DPC" in summary["model"]
    with pytest.raises(FileExistsError):
        pano_gpu.convert(checkpoint, py_out)
    with pytest.raises(pano_gpu.PanoGpuError):
        pano_gpu.convert(EXAMPLE, tmp_path / "image.safetensors")
