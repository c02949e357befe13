#!/usr/bin/env bash
# Multi-grasp v8 and v9 (docs/SIM.md, "v8" and "Round 9"): rounds of on-policy physics labels.  Each round the
# previous net (averaged over the eight symmetries, as served) proposes its own top 8 grasps on new scenes; each
# grasp is executed and its outcome becomes a +1 / -1 label (sim generate --model), so the grasps the net would
# pick and that fail become its negatives.  Then 2 epochs from a shipped net's weights over the round's scenes
# (twice), the shared 3,000 scenes and the Cornell crops (scripts/multigrasp_tools.sh); v4's opening scale 1.3
# (the labels store the net's own widths); the export averaged over the eight symmetries and its score
# calibrated on validation trials (objects 800-899, seed 101).
#   round 8 (shipped): v7 proposes (models/checkpoints/multigrasp-v7.pt) on 1,000 scenes of training objects
#            0-799, v4's weights fine-tuned, data seed 6
#   round 9 (not shipped): the tools -- v8 proposes (models/checkpoints/multigrasp-v8.pt) on 600 scenes of
#            procedural tools executed with the cell's fingers (a 16 mm closed gap, 6 mm above the table), the
#            camera 0.45-0.55 m up (the cell's 0.30 m fits no long tool in the generator's view), v8's weights
#            fine-tuned, data seed 7; stage validate: v9, then v8, in the cell on its validation tool scenes
#            and objects (multigrasp_validate.sh, 25 min each)
# Stages: generate (about 13 min on 2 cores), train (20 min), finish (5 min), choose (validation objects 800-899,
# seeds 100-102, against the proposer; 6 min), heldout (objects 900-999, seeds 1-4 x (30 single + 5 clutter
# scenes), against the proposer and the mask heuristic), clutter (the same objects and seeds, 20 clutter scenes a
# seed), validate (the cell's validation data, this round's net and then the proposer).
# Usage: bash scripts/train_onpolicy.sh VERSION [STAGE...]   (default: all stages; from any directory; writes
# runs/vVERSION and runs/sim-onpolicy-vVERSION, models untouched)
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-.venv/bin/python}
version=${1:?usage: train_onpolicy.sh VERSION [STAGE...]}
shift
stages=("$@"); [ ${#stages[@]} -gt 0 ] || stages=(generate train finish choose heldout)
run=runs/v$version data=runs/sim-onpolicy-v$version
case $version in
8) prev=7 proposer_checkpoint=models/checkpoints/multigrasp-v7.pt init=models/checkpoints/multigrasp-v4.pt seed=6
   folders=("$data:2") scenes=(--scenes 1000 --min-objects 1 --max-objects 5 --objects 0-799) ;;
9) prev=8 proposer_checkpoint=models/checkpoints/multigrasp-v8.pt init=models/checkpoints/multigrasp-v8.pt seed=7
   folders=("$data:2") scenes=(--scenes 600 --min-objects 1 --max-objects 4 --tools 1.0 --closed-gap 0.016
   --tip-clearance 0.006 --camera-height 0.45-0.55) ;;
*) echo "no on-policy round $version (8 or 9)" >&2; exit 2 ;;
esac
proposer=$run/proposer-v$prev.onnx
mkdir -p "$run"
export_() { "$PY" -m grasp_cli export "$1" --out "$2" --version "$3" --data ../shared/data/cornell-crops --symmetries all > /dev/null; }
evaluate() {  # NAME MODEL OBJECTS SEED BASELINES OUT SINGLE CLUTTER (skipped when OUT has its results)
  [ -f "$6/results.json" ] || OMP_NUM_THREADS=1 "$PY" -m sim evaluate --model "$2" --name "$1" --objects "$3" \
      --seed "$4" --baselines "$5" --single "$7" --clutter "$8" --physics randomised --quiet --out "$6" > /dev/null
}
side_by_side() {  # PREFIX NEW_BASELINES PREV_BASELINES SINGLE CLUTTER: held out 900-999, seeds 1-4, two lanes
  for s in 1 2 3 4; do
    evaluate "v$version" "$run/multigrasp-avg.onnx" 900-999 "$s" "$2" "$run/$1-v$version-s$s" "$4" "$5" &
    evaluate "v$prev" "$proposer" 900-999 "$s" "$3" "$run/$1-v$prev-s$s" "$4" "$5"
    wait
  done
}
for stage in "${stages[@]}"; do case $stage in
generate)
  export_ "$proposer_checkpoint" "$proposer" "$prev"
  OMP_NUM_THREADS=1 "$PY" -m sim generate --out "$data" "${scenes[@]}" --seed "$seed" --antipodal 1 --random 0 \
      --model "$proposer" --model-grasps 8 ;;
train)
  FINISH=0 INIT=$init bash scripts/multigrasp_tools.sh "$run" "$version" 0 "${folders[@]}" ;;
finish)
  "$PY" -m grasp_cli calibrate --checkpoint "$run/best.pt" --opening-scale 1.3 --out "$run/opened.pt"
  export_ "$run/opened.pt" "$run/opened-avg.onnx" "$version"
  "$PY" -m sim calibrate --model "$run/opened-avg.onnx" --objects 800-899 --seed 101 --single 100 --clutter 20 \
      --ranks 5 --out "$run/calibration-val" --quiet > /dev/null
  "$PY" -m grasp_cli calibrate --checkpoint "$run/opened.pt" --trials "$run/calibration-val/trials.json" \
      --out "$run/calibrated.pt"
  export_ "$run/calibrated.pt" "$run/multigrasp-avg.onnx" "$version" ;;
choose)
  for s in 100 101 102; do
    evaluate "v$version" "$run/multigrasp-avg.onnx" 800-899 "$s" none "$run/val-v$version-s$s" 120 30 &
    evaluate "v$prev" "$proposer" 800-899 "$s" none "$run/val-v$prev-s$s" 120 30
    wait
  done
  "$PY" scripts/sim_table.py --choose "$run"/val-v*-s10[0-2] --out "$run/choice.json" ;;
heldout)
  side_by_side heldout none heuristic 30 5
  "$PY" scripts/sim_table.py "$run"/heldout-v*-s[1-4] --out "$run/heldout.json" ;;
clutter)
  side_by_side clutter20 heuristic none 0 20
  "$PY" scripts/sim_table.py "$run"/clutter20-v*-s[1-4] --out "$run/clutter20.json" ;;
validate)  # the shipped models with this round's multi-avg, then the shipped ones (each skipped once it has run)
  # the shipped files but multi-avg, no manifest (the service serves every *.onnx of such a folder)
  mkdir -p "$run/models" && cp $("$PY" -c "from grasp import manifest; s = manifest.load()
print(' '.join(str(s.path(e)) for e in s.entries if e.alias != 'multi-avg'))") "$run/models/"
  cp "$run/multigrasp-avg.onnx" "$run/models/"
  for v in "$version:$run/models" "$prev:models"; do
    out=$run/validate-v${v%%:*}
    [ -s "$out.json" ] || bash scripts/multigrasp_validate.sh "${v#*:}" "$out" > "$out.json"
  done ;;
*) echo "unknown stage $stage (generate train finish choose heldout clutter validate)" >&2; exit 2 ;;
esac; done
