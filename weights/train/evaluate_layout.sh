#!/usr/bin/env bash
# Held-out evaluation of a layout network with pano-gpu itself: predicts the room mesh
# of every panorama of a `pano-gpu synth` folder and scores it against the folder's
# ground-truth layouts.
#
#   weights/train/evaluate_layout.sh WEIGHTS.safetensors TEST_DIR OUT_DIR [PANO_GPU]
#
# Writes OUT_DIR/pred/room_NNNNNN.obj, OUT_DIR/gt/room_NNNNNN.obj (links to the
# ground truth `_layout.obj`, named like the predictions: `eval layout` pairs files by
# name) and OUT_DIR/metrics.json (per file and the mean). PANO_GPU defaults to the
# release build.
set -euo pipefail
weights=$1
test_dir=$2
out=$3
pano_gpu=${4:-target/release/pano-gpu}

mkdir -p "$out/pred" "$out/gt"
for m in "$test_dir"/*_layout.obj; do
    s=$(basename "$m" _layout.obj)
    ln -sf "$(realpath "$m")" "$out/gt/$s.obj"
done
"$pano_gpu" layout "$test_dir" --weights "$weights" --out-dir "$out/pred" -o .obj --overwrite
"$pano_gpu" eval layout --pred "$out/pred" --gt "$out/gt" --json > "$out/metrics.json"
"$pano_gpu" eval layout --pred "$out/pred" --gt "$out/gt" | tail -n 3
