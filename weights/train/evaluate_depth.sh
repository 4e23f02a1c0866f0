#!/usr/bin/env bash
# Held-out evaluation of a depth network with pano-gpu itself: predicts every panorama
# of a `pano-gpu synth` folder and scores it against the folder's ground truth.
#
#   weights/train/evaluate_depth.sh WEIGHTS.safetensors TEST_DIR OUT_DIR [PANO_GPU]
#
# Writes OUT_DIR/pred/room_NNNNNN.exr, OUT_DIR/gt/room_NNNNNN.exr (links to the
# ground truth, named like the predictions: `eval depth` pairs files by name) and
# OUT_DIR/metrics.json (per file and the mean). PANO_GPU defaults to the release build.
set -euo pipefail
weights=$1
test_dir=$2
out=$3
pano_gpu=${4:-target/release/pano-gpu}

mkdir -p "$out/pred" "$out/gt"
for d in "$test_dir"/*_depth.exr; do
    s=$(basename "$d" _depth.exr)
    ln -sf "$(realpath "$d")" "$out/gt/$s.exr"
done
"$pano_gpu" depth "$test_dir" --weights "$weights" --out-dir "$out/pred" -o .exr --overwrite
"$pano_gpu" eval depth --pred "$out/pred" --gt "$out/gt" --json > "$out/metrics.json"
"$pano_gpu" eval depth --pred "$out/pred" --gt "$out/gt" | tail -n 3
