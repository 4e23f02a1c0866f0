#!/usr/bin/env bash
# The gpu tier's figures on a real GPU (docs/kernels.md, docs/benchmarks.md): both tiers'
# kernels and networks, DPC at 2048x4096, and PyTorch CUDA (FP32 with TF32 off and on)
# where PyTorch with CUDA is installed. Each step runs under its own timeout, so that a
# slow one costs only itself; the timeouts add up to 485 s. On a Linux machine with a
# GPU, its Vulkan driver and the Vulkan loader (docs/testing.md, "On a GPU"):
#
#   cargo build --release && mkdir -p .device && cp target/release/pano-gpu .device/
#   OUT=gpu_figures bash tests/device/gpu_figures.sh    # PANO_GPU=... for another binary
#
# Debian packages put in .gl/ (the Vulkan loader, for a machine without it) are unpacked
# first. The benches run seeded random weights: no weights file is needed.
#
# Writes into $OUT (default /tmp/gpu_figures) log.txt and figures.tar (`tar -xf` it)
# holding info.txt, one JSON file per bench (kernels_TIER.json, models_TIER.json,
# dpc_big_TIER.json), torch.jsonl and torch--tf32.jsonl (PyTorch CUDA, FP32 with TF32
# off and on, where PyTorch is installed). RES and BIG_RES override the two sizes
# (512x1024 and 2048x4096), e.g. for a quick try on lavapipe.
set -u
shopt -s nullglob
out=${OUT:-/tmp/gpu_figures}
mkdir -p "$out"
bin=${PANO_GPU:-.device/pano-gpu}
res=${RES:-512x1024}
big=${BIG_RES:-2048x4096}
# The log through tee waited for (a pipe, not a process substitution), so that it is
# complete when the script returns.
main() {
    for f in .gl/*.deb; do dpkg -x "$f" /; done
    ldconfig
    icd=/usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json
    [ -f "$icd" ] && export VK_DRIVER_FILES=$icd
    step() {
        local limit=$1 file=$2
        shift 2
        echo "== $* (at most ${limit} s) -> $file"
        timeout "$limit" "$@" >"$out/$file" || echo "!! exit $?: $*"
    }
    step 15 info.txt "$bin" info
    for tier in gpu cpu; do
        export PANO_GPU_TIER=$tier
        step 40 "kernels_$tier.json" "$bin" bench --kernels --runs 5 --json
        step 70 "models_$tier.json" "$bin" bench --model all --res "$res" --runs 5 --json
        step 45 "dpc_big_$tier.json" "$bin" bench --model dpc --res "$big" --runs 3 --json
    done
    unset PANO_GPU_TIER
    if python3 -c "import torch; assert torch.cuda.is_available()" 2>/dev/null; then
        for tf32 in "" --tf32; do
            step 40 "torch$tf32.jsonl" python3 tests/reference/torch_bench.py --device cuda $tf32 \
                --res "$res" --runs 5
            timeout 40 python3 tests/reference/torch_bench.py --device cuda $tf32 --model dpc \
                --res "$big" --runs 3 >>"$out/torch$tf32.jsonl" || echo "!! torch dpc $big$tf32"
        done
    else
        echo "!! no PyTorch with CUDA here: no PyTorch figures"
    fi
    # The figures go into one tar: one file to copy back from the machine.
    (cd "$out" && files=() && for f in *.txt *.json *.jsonl; do [ "$f" = log.txt ] || files+=("$f"); done &&
        tar -cf figures.tar "${files[@]}" && rm -f "${files[@]}") || echo "!! tar failed"
    echo "== figures.tar: $(tar -tf "$out/figures.tar" | tr '\n' ' ')"
}

main 2>&1 | tee -a "$out/log.txt"
