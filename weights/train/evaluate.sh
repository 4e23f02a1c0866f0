#!/usr/bin/env bash
# Held-out evaluation with pano-gpu itself: predicts every panorama of a test folder with
# a depth or a layout network (or takes the fixed box room) and scores it against the
# folder's ground truth.
#
#   weights/train/evaluate.sh depth|layout WEIGHTS.safetensors|box TEST_DIR OUT_DIR [PANO_GPU [FIT_DEPTH]]
#   weights/train/evaluate.sh dpc DPC_WEIGHTS TEST_DIR OUT_DIR [PANO_GPU]
#   weights/train/evaluate.sh validation OUT_DIR [PANO_GPU]
#   weights/train/evaluate.sh real OUT_DIR [PANO_GPU]
#
# TEST_DIR is a `pano-gpu synth` folder (truth STEM_depth.exr, STEM_layout.obj) or the
# Structured3D validation set's (../shared/data/s3d_validation: STEM_depth.png in mm,
# STEM_layout.txt corners, camera 1.6 m high). WEIGHTS `box` scores the fixed box room,
# 4 m x 4 m x 2.6 m, the camera centred 1.6 m above its floor: the baseline to beat.
# FIT_DEPTH (layout only): SliceNet weights whose depth the mesh is fitted to
# (`pano-gpu layout --depth-weights`), or a folder of EXR depth maps (metres) named
# like the panoramas (`--depth`), such as `dpc`'s OUT_DIR/lidar32_anchored/pred.
# Writes OUT_DIR/input (links to the panoramas), OUT_DIR/pred/STEM.{exr,obj}, OUT_DIR/gt
# (links to the truth, named like the predictions: `eval` pairs files by name) and
# OUT_DIR/metrics.json (per file and the mean); for depth also OUT_DIR/metrics_room.json
# and OUT_DIR/metrics_objects.json, the same scores on the walls, floor and ceiling alone
# and on what stands in front of them (`eval depth --region`, against the folder's
# layouts; views with under 1% of objects are left out of the second). `validation` scores every shipped
# default (DPC with each sparse input, OUT_DIR/dpc/; the layout also fitted to
# SliceNet's depth and to DPC's, anchored to the 32-beam LiDAR) and the box on the
# validation set (OUT_DIR/<task>_<model>/) and prints the table. `dpc` scores a DPC network on TEST_DIR with each sparse input of SPARSE below
# (simulated from the truth with `pano-gpu simulate`, seed 7; OUT_DIR/sparse/<input>/),
# the network's own depth (OUT_DIR/<input>/metrics.json) and, given samples, the depth
# anchored to them (`complete`'s default; OUT_DIR/<input>_anchored/), and the shipped
# SliceNet on the same rooms, and prints the table. `real` scores the defaults on the
# real captures (../shared/data/real_validation, REAL_DIR): SliceNet and DPC without
# samples on each depth map (`--gt-unit m --max-depth 10`), Deep3DLayout alone and
# fitted to SliceNet's depth on each corner label (`--corner-image` the image's size),
# and the box beside each, one row per model with the number of images and each
# image's score (OUT_DIR/scores.tsv); SLICENET_WEIGHTS, DPC_WEIGHTS, LAYOUT_WEIGHTS
# score others, TTA=N with `--tta N`. `validation` ends with the `real` table
# (OUT_DIR/real/): renders and real captures in rows of their own, never blended.
# PANO_GPU defaults to the release build.
set -euo pipefail
here=$(dirname "$(realpath "$0")")
repo=$(dirname "$(dirname "$here")")
box=4x4x2.6
camera_height=1.6

# Sparse inputs for `dpc`: name, then `pano-gpu simulate` options ("" = none).
SPARSE=("none|" "lidar16|--lidar beams=16,vfov=30,step=0.2,noise=0.01"
        "lidar32|--lidar beams=32,vfov=30,step=0.2,noise=0.01" "bernoulli2|--bernoulli 0.02"
        "features|--features 8000 --contrast 0.02")

# score_regions TEST_DIR OUT_PREFIX EVAL_DEPTH_OPTIONS...: the depth scores on the room
# and on the objects apart, against TEST_DIR's layouts: OUT_PREFIX_room.json and
# OUT_PREFIX_objects.json (empty where no view could be scored), OUT_PREFIX_<region>.log.
score_regions() {
    local test_dir=$1 prefix=$2 region
    shift 2
    local height=(--camera-height $camera_height)
    [[ " $* " == *" --camera-height "* ]] && height=()
    for region in room objects; do
        # The views left out (under 1% of the region) are listed in OUT_PREFIX_REGION.log.
        if ! "$pano_gpu" eval depth "$@" "${height[@]}" --layout "$test_dir" --region $region \
            --json > "${prefix}_$region.json" 2> "${prefix}_$region.log"; then
            echo "evaluate.sh: the $region region not scored: $(tail -n 1 "${prefix}_$region.log")" >&2
            : > "${prefix}_$region.json"
        fi
    done
}

if [ "${1:-}" = dpc ]; then
    weights=$2 test_dir=$3 out=$4
    pano_gpu=${5:-target/release/pano-gpu}
    "$0" depth "$repo/weights/slicenet_synth_256x512.safetensors" "$test_dir" "$out/slicenet" "$pano_gpu" > /dev/null
    depth_unit=() gt_unit=()
    if compgen -G "$test_dir/*_layout.txt" > /dev/null; then
        depth_unit=(--depth-unit structured3d) gt_unit=(--gt-unit structured3d)
    fi
    for entry in "${SPARSE[@]}"; do
        name=${entry%%|*} options=${entry#*|}
        mkdir -p "$out/sparse/$name"
        sparse=()
        if [ -n "$options" ]; then
            for t in "$out/slicenet/gt"/*; do
                s=$(basename "${t%.*}")
                image=()
                [ "$name" = features ] && image=(--image "$out/slicenet/input/$s.png")
                # shellcheck disable=SC2086  # the options are words
                "$pano_gpu" simulate "$t" "${depth_unit[@]}" $options "${image[@]}" \
                    --seed 7 -o "$out/sparse/$name/$s.exr" --overwrite > /dev/null
            done
            sparse=(--sparse "$out/sparse/$name")
        fi
        # The network's own depth (--no-anchor), and with a sparse input also the
        # depth anchored to it (complete's default; OUT_DIR/<input>_anchored).
        runs=("$name|")
        [ -n "$options" ] && runs=("$name|--no-anchor" "${name}_anchored|")
        for run in "${runs[@]}"; do
            folder=${run%%|*} flags=${run#*|}
            mkdir -p "$out/$folder"
            # shellcheck disable=SC2086  # the flags are words
            "$pano_gpu" complete "$out/slicenet/input" "${sparse[@]}" --weights "$weights" $flags \
                --out-dir "$out/$folder/pred" -o .exr --overwrite
            "$pano_gpu" eval depth --pred "$out/$folder/pred" --gt "$out/slicenet/gt" "${gt_unit[@]}" \
                --json > "$out/$folder/metrics.json"
            score_regions "$test_dir" "$out/$folder/metrics" --pred "$out/$folder/pred" \
                --gt "$out/slicenet/gt" "${gt_unit[@]}"
        done
    done
    python3 - "$out" "${SPARSE[@]%%|*}" <<'PY'
import json, os, sys
out, names = sys.argv[1], sys.argv[2:]


def region(prefix, name):
    path = f"{prefix}_{name}.json"
    return f"{json.load(open(path))['mean']['delta1']:.3f}" if os.path.getsize(path) else ""


print("| network | sparse input | MAE (m) | AbsRel | RMSE (m) | delta1 | delta1, room | delta1, objects |")
print("|---|---|---|---|---|---|---|---|")
runs = [("SliceNet", "slicenet", "none")] + [("DPC", n, n) for n in names]
runs += [("DPC, anchored", f"{n}_anchored", n) for n in names if n != "none"]
for net, name, label in runs:
    m = json.load(open(f"{out}/{name}/metrics.json"))["mean"]
    regions = [region(f"{out}/{name}/metrics", r) for r in ("room", "objects")]
    print(f"| {net} | {label} | " + " | ".join(f"{m[k]:.3f}" for k in ("mae", "abs_rel", "rmse", "delta1"))
          + " | " + " | ".join(regions) + " |")
PY
    exit 0
fi

if [ "${1:-}" = real ]; then
    out=$2
    pano_gpu=${3:-target/release/pano-gpu}
    real=${REAL_DIR:-$repo/../shared/data/real_validation}
    slicenet=${SLICENET_WEIGHTS:-$repo/weights/slicenet_synth_256x512.safetensors}
    dpc=${DPC_WEIGHTS:-$repo/weights/dpc_synth_256x512.safetensors}
    layout=${LAYOUT_WEIGHTS:-$repo/weights/layout_synth_256x512.safetensors}
    tta=(--tta "${TTA:-0}")
    mkdir -p "$out"
    : > "$out/scores.tsv"
    # score TASK MODEL FILE EVAL_OPTIONS...: one row of OUT_DIR/scores.tsv.
    score() {
        local task=$1 model=$2 file=$3
        shift 3
        "$pano_gpu" eval "$task" "$@" --json > "$out/last.json"
        python3 -c 'import json, sys; m = json.load(open(sys.argv[1]))["mean"]; print("\t".join([*sys.argv[2:], json.dumps(m)]))' \
            "$out/last.json" "$task" "$model" "$file" >> "$out/scores.tsv"
    }
    for gt in "$real"/*_depth.exr; do
        s=$(basename "$gt" _depth.exr) image=${gt%_depth.exr}.png
        opts=(--gt "$gt" --gt-unit m --max-depth 10)
        "$pano_gpu" depth "$image" --weights "$slicenet" "${tta[@]}" --resize-back -o "$out/$s.slicenet.exr" --overwrite
        score depth slicenet "$s" --pred "$out/$s.slicenet.exr" "${opts[@]}"
        "$pano_gpu" complete "$image" --weights "$dpc" "${tta[@]}" --resize-back -o "$out/$s.dpc.exr" --overwrite
        score depth "dpc, none" "$s" --pred "$out/$s.dpc.exr" "${opts[@]}"
        score depth box "$s" --box $box --camera-height $camera_height "${opts[@]}"
    done
    for label in "$real"/*.txt; do
        s=$(basename "$label" .txt)
        image=$(compgen -G "$real/$s.[pj][np]g" | head -n 1)
        # Corner labels are in the image's own pixels.
        size=$(python3 -c 'import sys; from PIL import Image; w, h = Image.open(sys.argv[1]).size; print(f"{h}x{w}")' "$image")
        opts=(--gt "$label" --corner-image "$size" --camera-height $camera_height)
        "$pano_gpu" layout "$image" --weights "$layout" -o "$out/$s.alone.obj" --overwrite
        score layout deep3dlayout "$s" --pred "$out/$s.alone.obj" "${opts[@]}"
        "$pano_gpu" layout "$image" --weights "$layout" --depth-weights "$slicenet" -o "$out/$s.fitted.obj" --overwrite
        score layout "deep3dlayout, fitted to SliceNet's depth" "$s" --pred "$out/$s.fitted.obj" "${opts[@]}"
        score layout box "$s" --box $box "${opts[@]}"
    done
    rm -f "$out/last.json"
    python3 - "$out/scores.tsv" <<'PY'
import json, sys
rows = {}
for line in open(sys.argv[1]):
    task, model, file, metrics = line.rstrip("\n").split("\t")
    rows.setdefault((task, model), []).append((file, json.loads(metrics)))
print("| task | model | images | " + " | ".join(["MAE (m)", "AbsRel", "delta1", "3D IoU", "2D IoU", "per image"]) + " |")
print("|---|---|---|---|---|---|---|---|---|")
for (task, model), scored in rows.items():
    keys = ("mae", "abs_rel", "delta1", "iou3d", "iou2d")
    cells = []
    for k in keys:
        values = [m[k] for _, m in scored if m.get(k) is not None]
        cells.append(f"{sum(values) / len(values):.3f}" if values and len(values) == len(scored) else "")
    main = "delta1" if task == "depth" else "iou3d"
    each = " / ".join(f"{m[main]:.3f}" for _, m in scored)
    print(f"| {task} | {model} | {len(scored)} | " + " | ".join(cells) + f" | {each} |")
PY
    exit 0
fi

if [ "${1:-}" = validation ]; then
    out=$2
    pano_gpu=${3:-target/release/pano-gpu}
    s3d=${S3D_DIR:-$repo/../shared/data/s3d_validation}
    # The DPC run scores the SliceNet default too (OUT_DIR/dpc/slicenet).
    "$0" dpc "$repo/weights/dpc_synth_256x512.safetensors" "$s3d" "$out/dpc" "$pano_gpu" > /dev/null
    layout=$repo/weights/layout_synth_256x512.safetensors
    for run in "depth box box" "layout deep3dlayout $layout" \
               "layout deep3dlayout_fitted $layout $repo/weights/slicenet_synth_256x512.safetensors" \
               "layout deep3dlayout_fitted_lidar32 $layout $out/dpc/lidar32_anchored/pred" \
               "layout box box"; do
        set -- $run
        "$0" "$1" "$3" "$s3d" "$out/$1_$2" "$pano_gpu" ${4:-} > /dev/null
    done
    python3 - "$out" "${SPARSE[@]%%|*}" <<'PY'
import json, os, sys
out, inputs = sys.argv[1], sys.argv[2:]


def region(folder, name):
    path = f"{out}/{folder}/metrics_{name}.json"
    if not os.path.exists(path) or not os.path.getsize(path):
        return None
    return json.load(open(path))["mean"]["delta1"]


rows = [("depth", "slicenet", "dpc/slicenet")] + [("depth", f"dpc, {i}", f"dpc/{i}") for i in inputs]
rows += [("depth", f"dpc, {i}, anchored", f"dpc/{i}_anchored") for i in inputs if i != "none"]
rows += [("depth", "box", "depth_box"), ("layout", "deep3dlayout", "layout_deep3dlayout"),
         ("layout", "deep3dlayout, fitted to SliceNet's depth", "layout_deep3dlayout_fitted"),
         ("layout", "deep3dlayout, fitted to DPC's depth, lidar32, anchored", "layout_deep3dlayout_fitted_lidar32"),
         ("layout", "box", "layout_box")]
print("| task | model | " + " | ".join(["MAE (m)", "AbsRel", "delta1", "delta1, room", "delta1, objects",
                                         "3D IoU", "2D IoU"]) + " |")
print("|---|---|---|---|---|---|---|---|---|")
for task, model, folder in rows:
    m = json.load(open(f"{out}/{folder}/metrics.json"))["mean"]
    cells = [m.get(k) for k in ("mae", "abs_rel", "delta1")] + [region(folder, r) for r in ("room", "objects")]
    cells += [m.get(k) for k in ("iou3d", "iou2d")]
    print(f"| {task} | {model} | " + " | ".join("" if c is None else f"{c:.3f}" for c in cells) + " |")
PY
    echo
    echo "Real captures (../shared/data/real_validation):"
    "$0" real "$out/real" "$pano_gpu" 2> "$out/real.log"
    exit 0
fi

task=$1
weights=$2
test_dir=$3
out=$4
pano_gpu=${5:-target/release/pano-gpu}
fit=()
if [ -n "${6:-}" ]; then
    if [ "$task" != layout ] || [ "$weights" = box ]; then
        echo "evaluate.sh: FIT_DEPTH is for a layout network, not '$task $weights'" >&2
        exit 2
    fi
    if [ -d "$6" ]; then fit=(--depth "$6"); else fit=(--depth-weights "$6"); fi
fi
if compgen -G "$test_dir/*_layout.txt" > /dev/null; then
    # Structured3D: 16-bit depth in millimetres, corner annotations.
    case $task in
        depth) truth=_depth.png ext=.png score=(--gt-unit structured3d) ;;
        layout) truth=_layout.txt ext=.txt score=(--camera-height $camera_height) ;;
        *) echo "evaluate.sh: the task is depth or layout, not '$task'" >&2; exit 2 ;;
    esac
else
    case $task in
        depth) truth=_depth.exr ext=.exr score=() ;;
        layout) truth=_layout.obj ext=.obj score=() ;;
        *) echo "evaluate.sh: the task is depth or layout, not '$task'" >&2; exit 2 ;;
    esac
fi
pred_ext=$([ "$task" = depth ] && echo .exr || echo .obj)

mkdir -p "$out/input" "$out/pred" "$out/gt"
# Links of an earlier run (only links: nothing else there is removed).
find "$out/input" "$out/gt" -maxdepth 1 -type l -delete
for t in "$test_dir"/*"$truth"; do
    s=$(basename "$t" "$truth")
    ln -sf "$(realpath "$t")" "$out/gt/$s$ext"
    ln -sf "$(realpath "$test_dir/$s.png")" "$out/input/$s.png"
done
if [ "$weights" = box ]; then
    predicted=(--box $box)
    [ "$task" = depth ] && predicted+=(--camera-height $camera_height)
else
    "$pano_gpu" "$task" "$out/input" --weights "$weights" "${fit[@]}" --out-dir "$out/pred" \
        -o "$pred_ext" --overwrite
    predicted=(--pred "$out/pred")
fi
"$pano_gpu" eval "$task" "${predicted[@]}" --gt "$out/gt" "${score[@]}" --json > "$out/metrics.json"
if [ "$task" = depth ]; then
    score_regions "$test_dir" "$out/metrics" "${predicted[@]}" --gt "$out/gt" "${score[@]}"
fi
"$pano_gpu" eval "$task" "${predicted[@]}" --gt "$out/gt" "${score[@]}" | tail -n 3
