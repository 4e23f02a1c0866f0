//! Every reader of user input under seeded mutations of valid files: PNG (8- and
//! 16-bit), JPEG, 16-bit PNG depth, EXR, safetensors, PyTorch checkpoints (zip and
//! legacy), OBJ and `label_cor`. Each case must end in a value or an error: no panic,
//! no hang (a watchdog per case), and bounded memory (the peak a case allocates, by a
//! counting allocator, on the thread that reads; worker threads a decoder spawns are
//! not counted). No GPU is needed.
//!
//! `PANO_MUTATIONS=N` runs N cases per seed file instead of the default (for long runs),
//! `PANO_MUTATION_SEED=S` another series of cases.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::Duration;

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

use pano_gpu::io::{DEFAULT_MAX_RANGE, DepthMap, PngDepth, RgbImage};

/// Counts the bytes each thread holds and the most it held since the last reset.
struct Counting;

thread_local! {
    static HELD: Cell<usize> = const { Cell::new(0) };
    static PEAK: Cell<usize> = const { Cell::new(0) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() {
            let _ = HELD.try_with(|h| {
                let now = h.get() + layout.size();
                h.set(now);
                let _ = PEAK.try_with(|m| m.set(m.get().max(now)));
            });
        }
        p
    }

    unsafe fn dealloc(&self, p: *mut u8, layout: Layout) {
        unsafe { System.dealloc(p, layout) };
        let _ = HELD.try_with(|h| h.set(h.get().saturating_sub(layout.size())));
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

/// The most one case may allocate: a decoder's buffer for the largest image a header
/// may claim (`MAX_PIXELS` of 16-bit RGBA), plus room for the rest. A mutated header
/// can claim that much (measured: a 531-byte PNG claiming 64x1048608 16-bit RGB took
/// 384 MiB before its missing data was found); more would be a size believed past the
/// limit.
const MAX_CASE_BYTES: usize = pano_gpu::io::MAX_PIXELS as usize * 8 + (64 << 20);
/// The longest one case may take (seconds); the slowest valid seed reads in ~10 ms.
const MAX_CASE_SECONDS: u64 = 20;

fn cases_per_seed(default: usize) -> usize {
    std::env::var("PANO_MUTATIONS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("pano-gpu-inputs-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// One seeded mutation of `seed`: bytes flipped, a 32-bit field overwritten with an
/// extreme value, a cut, an insertion or a repeated chunk; half of them within the
/// first `header` bytes, where formats keep their sizes and counts.
fn mutate(seed: &[u8], header: usize, rng: &mut StdRng) -> Vec<u8> {
    let mut b = seed.to_vec();
    let at = |rng: &mut StdRng, len: usize| {
        if rng.random_bool(0.5) {
            rng.random_range(0..header.min(len).max(1))
        } else {
            rng.random_range(0..len.max(1))
        }
    };
    for _ in 0..rng.random_range(1..=3) {
        if b.is_empty() {
            break;
        }
        match rng.random_range(0..5) {
            0 => {
                for _ in 0..rng.random_range(1..=4) {
                    let i = at(rng, b.len());
                    b[i] ^= 1 << rng.random_range(0..8);
                }
            }
            1 => {
                let i = at(rng, b.len().saturating_sub(4)).min(b.len().saturating_sub(4));
                let v: u32 =
                    [0, 1, 0x7fff_ffff, 0xffff_ffff, 0x8000_0000, 0xffff][rng.random_range(0..6)];
                let bytes = if rng.random_bool(0.5) {
                    v.to_le_bytes()
                } else {
                    v.to_be_bytes()
                };
                let end = (i + 4).min(b.len());
                b[i..end].copy_from_slice(&bytes[..end - i]);
            }
            2 => b.truncate(rng.random_range(0..b.len())),
            3 => {
                let i = at(rng, b.len());
                let junk: Vec<u8> = (0..rng.random_range(1..64)).map(|_| rng.random()).collect();
                b.splice(i..i, junk);
            }
            _ => {
                let i = at(rng, b.len());
                let j = (i + rng.random_range(1..256)).min(b.len());
                let chunk = b[i..j].to_vec();
                let k = at(rng, b.len());
                b.splice(k..k, chunk);
            }
        }
    }
    b
}

/// Recomputes the CRC of every whole chunk of a (mutated) PNG, so that mutations reach
/// the decoder's handling of sizes and data rather than stopping at the checksum.
fn with_png_checksums(mut b: Vec<u8>) -> Vec<u8> {
    let mut at = 8;
    while at + 12 <= b.len() {
        let len = u32::from_be_bytes(b[at..at + 4].try_into().unwrap()) as usize;
        let Some(end) = (at + 8).checked_add(len).filter(|&e| e + 4 <= b.len()) else {
            break;
        };
        let crc = crc32fast::hash(&b[at + 4..end]);
        b[end..end + 4].copy_from_slice(&crc.to_be_bytes());
        at = end + 4;
    }
    b
}

/// What a reader did with one case.
enum Outcome {
    Read,
    Refused,
}

/// Runs `read` on `cases` mutations of `seed` written to `name` (whose extension the
/// reader may go by); fails on a panic, a case over the time or memory bound. Returns
/// (read, refused) counts.
fn fuzz(
    name: &str,
    seed: Vec<u8>,
    header: usize,
    cases: usize,
    read: fn(&Path) -> Outcome,
) -> (usize, usize) {
    let dir = scratch(name.replace('.', "_").as_str());
    let path = dir.join(name);
    std::fs::write(&path, &seed).unwrap();
    assert!(
        matches!(read(&path), Outcome::Read),
        "{name}: the seed itself must read"
    );
    let run: u64 = std::env::var("PANO_MUTATION_SEED")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(0);
    let mut rng = StdRng::seed_from_u64(seed.len() as u64 ^ 0x9e37_79b9 ^ run.rotate_left(32));
    let (mut ok, mut refused) = (0, 0);
    for case in 0..cases {
        let mut bytes = mutate(&seed, header, &mut rng);
        if name.ends_with(".png") && rng.random_bool(0.7) {
            bytes = with_png_checksums(bytes);
        }
        std::fs::write(&path, &bytes).unwrap();
        let (tx, rx) = mpsc::channel();
        let file = path.clone();
        std::thread::spawn(move || {
            PEAK.with(|m| m.set(0));
            HELD.with(|h| h.set(0));
            let result = std::panic::catch_unwind(|| read(&file));
            let panicked = result.is_err();
            let was_read = matches!(result, Ok(Outcome::Read));
            let _ = tx.send((was_read, panicked, PEAK.with(Cell::get)));
        });
        let (was_read, panicked, peak) = rx
            .recv_timeout(Duration::from_secs(MAX_CASE_SECONDS))
            .unwrap_or_else(|_| {
                let kept = dir.join(format!("hang-{case}-{name}"));
                std::fs::write(&kept, &bytes).unwrap();
                panic!(
                    "{name} case {case}: no answer in {MAX_CASE_SECONDS} s (kept as {})",
                    kept.display()
                )
            });
        if panicked || peak > MAX_CASE_BYTES {
            let kept = dir.join(format!("case-{case}-{name}"));
            std::fs::write(&kept, &bytes).unwrap();
            assert!(
                !panicked,
                "{name} case {case}: the reader panicked (kept as {})",
                kept.display()
            );
            panic!(
                "{name} case {case}: {} MiB allocated (kept as {})",
                peak >> 20,
                kept.display()
            );
        }
        if was_read {
            ok += 1;
        } else {
            refused += 1;
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    eprintln!("{name}: {cases} mutations, {ok} read, {refused} refused");
    (ok, refused)
}

fn outcome<T, E>(r: Result<T, E>) -> Outcome {
    match r {
        Ok(_) => Outcome::Read,
        Err(_) => Outcome::Refused,
    }
}

fn encoded(img: image::DynamicImage, format: image::ImageFormat) -> Vec<u8> {
    let mut bytes = std::io::Cursor::new(Vec::new());
    img.write_to(&mut bytes, format).unwrap();
    bytes.into_inner()
}

fn gradient(w: u32, h: u32) -> image::RgbImage {
    image::RgbImage::from_fn(w, h, |x, y| {
        image::Rgb([(x * 4) as u8, (y * 8) as u8, ((x ^ y) * 3) as u8])
    })
}

fn depth_map() -> DepthMap {
    DepthMap {
        width: 64,
        height: 32,
        metres: (0..64 * 32).map(|i| 0.5 + (i % 97) as f32 * 0.05).collect(),
    }
}

fn read_rgb(path: &Path) -> Outcome {
    outcome(RgbImage::read(path))
}

fn read_depth(path: &Path) -> Outcome {
    outcome(DepthMap::read(path, PngDepth::parse("mm").unwrap()))
}

/// As `read_depth`, then held to the range as every command holds a map: no pixel
/// beyond it stays a depth, and as a sparse map it is refused or within range.
fn read_depth_in_range(path: &Path) -> Outcome {
    let Ok(mut map) = DepthMap::read(path, PngDepth::parse("mm").unwrap()) else {
        return Outcome::Refused;
    };
    if let Ok(sparse) = map.to_sparse_tensor(path, [8, 16], DEFAULT_MAX_RANGE) {
        assert!(
            sparse
                .data
                .iter()
                .all(|&d| (0.0..=DEFAULT_MAX_RANGE).contains(&d))
        );
    }
    map.keep_valid(DEFAULT_MAX_RANGE);
    assert!(
        map.metres
            .iter()
            .all(|&d| (0.0..=DEFAULT_MAX_RANGE).contains(&d))
    );
    Outcome::Read
}

#[test]
fn images() {
    let n = cases_per_seed(600);
    let rgb8 = image::DynamicImage::ImageRgb8(gradient(64, 32));
    let rgb16 = image::DynamicImage::ImageRgb16(image::ImageBuffer::from_fn(64, 32, |x, y| {
        image::Rgb([(x * 1000) as u16, (y * 2000) as u16, 40000])
    }));
    fuzz(
        "rgb8.png",
        encoded(rgb8.clone(), image::ImageFormat::Png),
        64,
        n,
        read_rgb,
    );
    fuzz(
        "rgb16.png",
        encoded(rgb16, image::ImageFormat::Png),
        64,
        n,
        read_rgb,
    );
    fuzz(
        "rgb.jpg",
        encoded(rgb8, image::ImageFormat::Jpeg),
        700,
        n,
        read_rgb,
    );
}

#[test]
fn depth_maps() {
    let n = cases_per_seed(600);
    let dir = scratch("depth-seeds");
    let (png, exr) = (dir.join("d.png"), dir.join("d.exr"));
    depth_map()
        .write_png16(&png, PngDepth::parse("mm").unwrap())
        .unwrap();
    depth_map().write_exr(&exr).unwrap();
    fuzz("depth.png", std::fs::read(&png).unwrap(), 64, n, read_depth);
    fuzz(
        "depth.exr",
        std::fs::read(&exr).unwrap(),
        400,
        n,
        read_depth,
    );
    // As 3D60 and Pano3D write them: 1e10 where there is no depth.
    let far = dir.join("far.exr");
    let mut marked = depth_map();
    for d in marked.metres.iter_mut().step_by(5) {
        *d = 1e10;
    }
    marked.write_exr(&far).unwrap();
    fuzz(
        "depth_far.exr",
        std::fs::read(&far).unwrap(),
        400,
        n,
        read_depth_in_range,
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn weights() {
    use safetensors::{Dtype, tensor::TensorView};
    let a: Vec<f32> = (0..96).map(|i| i as f32 * 0.01).collect();
    let b: Vec<u16> = (0..24)
        .map(|i| half::f16::from_f32(i as f32).to_bits())
        .collect();
    let n: i64 = 7;
    let bytes = safetensors::serialize(
        [
            (
                "conv.weight",
                TensorView::new(Dtype::F32, vec![4, 2, 3, 4], bytemuck::cast_slice(&a)).unwrap(),
            ),
            (
                "conv.bias",
                TensorView::new(Dtype::F16, vec![24], bytemuck::cast_slice(&b)).unwrap(),
            ),
            (
                "bn.num_batches_tracked",
                TensorView::new(Dtype::I64, vec![], bytemuck::bytes_of(&n)).unwrap(),
            ),
        ],
        Some([("model".to_string(), "dpc".to_string())].into()),
    )
    .unwrap();
    let cases = cases_per_seed(1500);
    fuzz("w.safetensors", bytes, 300, cases, |p| {
        outcome(pano_gpu::Weights::load(p))
    });
}

#[test]
fn checkpoints() {
    let dumps = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/reference/dumps/checkpoints");
    let n = cases_per_seed(150);
    let read = |p: &Path| outcome(pano_gpu::checkpoint::read(p));
    // The pickle comes first in both formats (zip: the first member, stored).
    for (name, file) in [
        ("zip.pth", "dpc_tiny_dataparallel.pth"),
        ("legacy.pth", "deep3dlayout_tiny_legacy.pth"),
    ] {
        fuzz(
            name,
            std::fs::read(dumps.join(file)).unwrap(),
            8192,
            n,
            read,
        );
    }
}

#[test]
fn meshes_and_corners() {
    let n = cases_per_seed(800);
    let room = pano_gpu::geometry::mesh::TriangleMesh::cuboid([-2.0, -1.5, -1.6], [3.0, 2.5, 1.2]);
    let dir = scratch("mesh-seed");
    let obj = dir.join("room.obj");
    room.write(&obj, pano_gpu::geometry::Axes::Network).unwrap();
    fuzz("room.obj", std::fs::read(&obj).unwrap(), 200, n, |p| {
        outcome(pano_gpu::geometry::mesh::TriangleMesh::read_obj(p))
    });
    let _ = std::fs::remove_dir_all(&dir);
    let corners = "100 150\n100 380\n350 160\n350 370\n600 150\n600 380\n850 160\n850 370\n";
    fuzz("room_cor.txt", corners.as_bytes().to_vec(), 64, n, |p| {
        let text = String::from_utf8_lossy(&std::fs::read(p).unwrap()).into_owned();
        outcome(pano_gpu::metrics::layout::room_from_corners(
            &text,
            [1024, 512],
            1.6,
        ))
    });
}

/// Images and EXRs whose headers claim more than `MAX_PIXELS` are refused from the
/// header, with the limit named, before their pixels are allocated.
#[test]
fn huge_claims_are_refused_before_allocation() {
    let dir = scratch("huge");
    // A PNG whose IHDR says 100000 x 100000 (CRC fixed so that only the size is odd).
    let mut png = encoded(
        image::DynamicImage::ImageRgb8(gradient(8, 4)),
        image::ImageFormat::Png,
    );
    png[16..20].copy_from_slice(&100_000u32.to_be_bytes());
    png[20..24].copy_from_slice(&100_000u32.to_be_bytes());
    let crc = crc32fast::hash(&png[12..29]);
    png[29..33].copy_from_slice(&crc.to_be_bytes());
    let path = dir.join("huge.png");
    std::fs::write(&path, &png).unwrap();
    for err in [
        RgbImage::read(&path).err().expect("refused").to_string(),
        DepthMap::read(&path, PngDepth::parse("mm").unwrap())
            .expect_err("refused")
            .to_string(),
    ] {
        assert!(
            err.contains("100000x100000") && err.contains(&pano_gpu::io::MAX_PIXELS.to_string()),
            "{err}"
        );
    }
    // An EXR whose data window claims 2^20 x 2^20: written small, then its header edited.
    let exr = dir.join("huge.exr");
    depth_map().write_exr(&exr).unwrap();
    let mut bytes = std::fs::read(&exr).unwrap();
    let at = find(&bytes, b"dataWindow\0box2i\0").expect("a data window") + 17 + 4;
    // box2i: xMin, yMin, xMax, yMax (i32).
    bytes[at + 8..at + 12].copy_from_slice(&((1 << 20) - 1i32).to_le_bytes());
    bytes[at + 12..at + 16].copy_from_slice(&((1 << 20) - 1i32).to_le_bytes());
    std::fs::write(&exr, &bytes).unwrap();
    let (tx, rx) = mpsc::channel();
    let file = exr.clone();
    std::thread::spawn(move || {
        PEAK.with(|m| m.set(0));
        let err = DepthMap::read_exr(&file).err().map(|e| e.to_string());
        let _ = tx.send((err, PEAK.with(Cell::get)));
    });
    let (err, peak) = rx
        .recv_timeout(Duration::from_secs(MAX_CASE_SECONDS))
        .expect("an answer");
    let err = err.expect("refused");
    assert!(
        err.contains("1048576x1048576") && err.contains(&pano_gpu::io::MAX_PIXELS.to_string()),
        "{err}"
    );
    assert!(
        peak < 16 << 20,
        "{} MiB allocated before refusing",
        peak >> 20
    );
    let _ = std::fs::remove_dir_all(&dir);
}

fn find(haystack: &[u8], needle: &[u8]) -> Option<usize> {
    haystack.windows(needle.len()).position(|w| w == needle)
}

/// The per-thread count the memory bound relies on does count.
#[test]
fn the_allocation_counter_counts() {
    let peak = std::thread::spawn(|| {
        PEAK.with(|m| m.set(0));
        HELD.with(|h| h.set(0));
        let v = vec![1u8; 32 << 20];
        drop(std::hint::black_box(v));
        PEAK.with(Cell::get)
    })
    .join()
    .unwrap();
    assert!(peak >= 32 << 20, "{peak}");
}
