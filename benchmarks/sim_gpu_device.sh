#!/usr/bin/env bash
# The rope twin's GPU figures on the lent machine (device tool), after the wheel parts of
# `../shared/tools/device-wheels.sh warp-lang==1.19.0 newton==1.8.0` were copied to ~/dw.
# Writes sim_gpu.json (throughput: 1, 64, 1024 ropes), sim_gpu_parity.json (GPU vs CPU) and
# sim_gpu_settings.json (the cheaper / dearer settings at 1024 ropes) under $OUT.
# T1, T2, T3: time limits (s) of the three parts; 0 skips the second or third.
set -uo pipefail
out=${OUT:-/tmp/out}
mkdir -p ~/dw "$out"
cp .dwheels*/* ~/dw/ 2>/dev/null
(cd ~/dw && for b in $(ls *.part00 | sed 's/\.part00$//'); do cat "$b".part* > "$b"; done)
python3 -m pip install -q --no-index --no-deps --no-compile --target /tmp/site ~/dw/*.whl
export PYTHONPATH=/tmp/site
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv | tee "$out/gpu.txt"
timeout "${T1:-300}" python3 benchmarks/sim_bench.py --gpu --worlds 1,64,1024 --frames 60 \
  --out "$out/sim_gpu.json" 2>&1 | grep -v "^Warp\|^Module" | tee "$out/sim_gpu.log"
[ "${T2:-120}" -gt 0 ] && timeout "${T2:-120}" python3 benchmarks/sim_gpu_parity.py --ropes 8 --frames 120 \
  --out "$out/sim_gpu_parity.json" 2>&1 | grep -v "^Warp\|^Module" | tee "$out/parity.log"
[ "${T3:-120}" -gt 0 ] && timeout "${T3:-120}" python3 benchmarks/sim_bench.py --gpu --worlds 1024 --frames 60 \
  --settings 4x2x2,10x2x2x53 --out "$out/sim_gpu_settings.json" 2>&1 | grep -v "^Warp\|^Module" \
  | tee "$out/settings.log"
