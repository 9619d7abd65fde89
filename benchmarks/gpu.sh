#!/usr/bin/env bash
# The GPU check, one short script (a few minutes on a GPU): the device and versions, the
# MPSP-RK4 and G-MPSP bench at batch 1 ... 10^5 and N = 2000, and a 10^5-scenario sweep.
#
#   benchmarks/gpu.sh            # on the GPU machine, from an installed checkout
#   benchmarks/gpu.sh --smoke    # anywhere (CPU too): batch 1 and 4, N = 50, an 8-row sweep
#                                # (under two minutes on a 2-core CPU, nearly all of it compiling)
#
# Each batch is its own bench call: one that does not fit the device's memory is refused by
# sff-jax before it runs (the line says so) and the script goes on with the next. On an H100 the target is
# 10^5 scenarios x 10 MPSP-RK4 iterations at N = 2000 in under 2 s: 10 x the "iter [ms]" column
# of the mpsp row at batch 100000. Results go in docs/performance.md with the GPU named.
set -uo pipefail
cd "$(dirname "$0")/.."

if [ "${1:-}" = "--smoke" ]; then
    BATCHES="1,4"; N=50; E_AXIS="0:0.3:2"; RHO_AXIS="2:20:4"; CHUNK=4  # one bench call
else
    BATCHES="1 10 100 1000 10000 100000"; N=2000; E_AXIS="0:0.3:100"; RHO_AXIS="2:20:1000"
    CHUNK=16384
fi
OUT="$(mktemp -d "${TMPDIR:-/tmp}/sff_jax_gpu_XXXXXX")"
trap 'rm -rf "$OUT"' EXIT

echo "== device and versions ($(date -u +%Y-%m-%dT%H:%MZ))"
command -v nvidia-smi > /dev/null && nvidia-smi --query-gpu=name,memory.total,driver_version \
    --format=csv,noheader
python - <<'EOF'
import json
import jax
import sff_jax as sj
print(json.dumps(sj.environment()))
print("devices:", ", ".join(f"{d.platform}:{d.device_kind}" for d in jax.devices()))
EOF

echo "== bench: MPSP-RK4 and G-MPSP, N = $N"
for batch in $BATCHES; do
    sff-jax bench --methods mpsp,gmpsp --batch "$batch" --N "$N" 2> "$OUT/bench.err" \
        | grep -Ev "^(device|XLA_FLAGS|G-MPSP / MPSP)" \
        || echo "batch $batch: $(tail -n 1 "$OUT/bench.err")"
done

echo "== sweep: MPSP-RK4, chief e $E_AXIS x final rho $RHO_AXIS, N = $N, chunk $CHUNK"
# thesis-mpsp-ecc as a scenario file, with t_f = N s (Δt = 1 s)
sff-jax scenarios show thesis-mpsp-ecc --toml \
    | sed -e "s/^tf_s = .*/tf_s = $N.0/" -e "s/^dt_s = .*/dt_s = 1.0/" > "$OUT/base.toml"
start=$(date +%s.%N)
sff-jax sweep --method mpsp --scenario-file "$OUT/base.toml" --axis "chief.e=$E_AXIS" \
    --axis "deputy.final.rho_km=$RHO_AXIS" --chunk "$CHUNK" --out "$OUT/sweep" --json \
    2> "$OUT/sweep.err" > "$OUT/sweep.json"
status=$?
end=$(date +%s.%N)
python - "$OUT/sweep.json" "$status" "$start" "$end" <<'EOF'
import json, sys
path, status, start, end = sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4])
try:
    with open(path, encoding="utf-8") as f:
        s = json.load(f)
except (OSError, ValueError):
    sys.exit(f"sweep failed (exit status {status}); see its stderr")
stats = s["summary"]
print(f"{stats['scenarios']} scenarios, {stats['converged']} converged, success rate "
      f"{stats['success_rate']:.4f}, median truth error "
      f"{stats['terminal_position_error']['q50']:.2e} km; exit status {status}, wall "
      f"{end - start:.1f} s (process start and compile included)")
EOF
[ "$status" -eq 0 ] || { tail -n 5 "$OUT/sweep.err"; exit "$status"; }
