#!/usr/bin/env bash
# Held-out evaluation with pano-gpu itself: predicts every panorama of a `pano-gpu synth`
# folder with a depth or a layout network and scores it against the folder's ground
# truth (`STEM_depth.exr` or `STEM_layout.obj`).
#
#   weights/train/evaluate.sh depth|layout WEIGHTS.safetensors TEST_DIR OUT_DIR [PANO_GPU]
#
# Writes OUT_DIR/pred/room_NNNNNN.{exr,obj}, OUT_DIR/gt/room_NNNNNN.{exr,obj} (links to
# the ground truth, named like the predictions: `eval` pairs files by name) and
# OUT_DIR/metrics.json (per file and the mean). PANO_GPU defaults to the release build.
set -euo pipefail
task=$1
weights=$2
test_dir=$3
out=$4
pano_gpu=${5:-target/release/pano-gpu}
case $task in
    depth) truth=_depth.exr ext=.exr ;;
    layout) truth=_layout.obj ext=.obj ;;
    *) echo "evaluate.sh: the task is depth or layout, not '$task'" >&2; exit 2 ;;
esac

mkdir -p "$out/pred" "$out/gt"
for t in "$test_dir"/*"$truth"; do
    s=$(basename "$t" "$truth")
    ln -sf "$(realpath "$t")" "$out/gt/$s$ext"
done
"$pano_gpu" "$task" "$test_dir" --weights "$weights" --out-dir "$out/pred" -o "$ext" --overwrite
"$pano_gpu" eval "$task" --pred "$out/pred" --gt "$out/gt" --json > "$out/metrics.json"
"$pano_gpu" eval "$task" --pred "$out/pred" --gt "$out/gt" | tail -n 3
