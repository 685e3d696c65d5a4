#!/usr/bin/env bash
# Dry run on the CPU of the GPU batch (benchmarks/paper_table_device.sh) with tiny models and a
# budget of seconds: the data goes through policy-arrays, is cut into parts as device-parts.sh
# does and unpacked by the device script, then trained, evaluated and reported end to end.
#
#   bash benchmarks/paper_table_dryrun.sh DATASET [BUDGET_S] [WORK_DIR]
#
# DATASET: a processed dataset (derived playbacks) with wrist RGB + depth. If it has no val
# demos, the last train demo is used as val (said so). The depth travels at 16x16 (as the
# paper batch carries it at 112x112); the image variants' closed loop (slow on a CPU: views
# rendered every frame) only with CL_VARIANTS=particles,vision,rgbd. Results: WORK_DIR/out
# (what the device call returns) and WORK_DIR/report (table.md, plots). PYTHON: the
# interpreter (default python3). The warp kernel cache stays the user's (WARP_CACHE_PATH).
set -euo pipefail
ds=${1:?usage: paper_table_dryrun.sh DATASET [BUDGET_S] [WORK_DIR]}
budget=${2:-60}
work=${3:-$(mktemp -d)}
py=${PYTHON:-python3}
cd "$(git rev-parse --show-toplevel)"
mkdir -p .policy_data "$work"
npz=.policy_data/dryrun.npz
"$py" -m app policy-arrays "$ds" "$npz" --cameras left,right --depth --depth-size 16x16 \
  --skip-unprocessed
"$py" - "$npz" <<'PY'
import sys
from core.policy.dataset import load_npz, read_npz_meta, save_npz
demos = load_npz(sys.argv[1], cameras=())  # videos stay encoded
if not any(d.split == "val" for d in demos):
    last = [d for d in demos if d.split == "train"][-1]
    last.split = "val"
    print(f"dry run: no val demos; {last.demo_id} used as val")
    save_npz(sys.argv[1], demos, read_npz_meta(sys.argv[1]))
PY
export WARP_CACHE_PATH=${WARP_CACHE_PATH:-$HOME/.cache/warp}
export HOME=$work/home
rm -rf "$HOME/dp" "$work/out" "$work/runs"
mkdir -p "$HOME/dp"
tar -czf - "$npz" | split -b 1M -d -a 2 - "$HOME/dp/data.tar.gz.part"
rm "$npz"  # the device script must rebuild it from the parts
OUT=$work/out DATA=$npz RUNS=$work/runs PYTHON=$py SEEDS=${SEEDS:-0,1,2} \
  EXTRA_TRAIN="--tiny --device cpu --eval-every 10 --batch-size 8 --image-size 32x32 --reserve 30 --grace 240" \
  EXTRA_EVAL="--device cpu --iters 5 --closed-loop-variants ${CL_VARIANTS:-particles}" \
  bash benchmarks/paper_table_device.sh all "$budget"
"$py" benchmarks/paper_table_report.py "$work/out" --out "$work/report"
ls -la "$work/out" "$work/report"
