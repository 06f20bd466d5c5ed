#!/usr/bin/env bash
# GPU benchmark for a machine with a real GPU and a Vulkan (or Metal) driver.
#
#   scripts/gpu-bench.sh            # STEPS=200 by default
#
# 1. builds the release binary;
# 2. runs the GPU tests with SQUALL_REQUIRE_GPU=1 (they fail instead of skipping without an
#    adapter), so the numbers below come from kernels that just passed parity;
# 3. prints `squall bench lti --backend gpu` for S ∈ {16384, 131072, 1048576} ×
#    n ∈ {24, 48, 96}, f32 and (where the adapter has SHADER_F64) f64: one JSON line each,
#    then a table. Every line carries, from the same run on the same systems, the CPU fast
#    kernel (sim/cpu/lti.rs, on a prefix sized to ~3e10 flops) and the naive f64 baseline,
#    and the parity of the GPU metrics against the latter.
#
# Time: K = 200 steps (the 1-cos gust is 29 steps; the rest is free response). The largest
# case, S = 1048576 at n = 96, is 2e12 flops per repetition — about 1–4 s on an H100-class
# GPU (bandwidth-bound: 37 KB of f32 matrix per sample-step) — so the 18 cases, 3 timed
# repetitions each, their CPU comparisons and workload generation fit in under 5 minutes
# on a 16-core host after the build. Lower STEPS to go faster.
set -euo pipefail
cd "$(dirname "$0")/.."
STEPS="${STEPS:-200}"

cargo build --release --locked
bin=target/release/squall

echo "== GPU tests (SQUALL_REQUIRE_GPU=1)"
if cargo nextest --version >/dev/null 2>&1; then
  SQUALL_REQUIRE_GPU=1 cargo nextest run --release --locked --test gpu
else
  SQUALL_REQUIRE_GPU=1 cargo test --release --locked --test gpu
fi

echo "== adapters"
"$bin" backends

out="$(mktemp -d)/gpu-bench.jsonl"
echo "== bench lti --backend gpu (K = $STEPS; JSON lines in $out)"
for n in 24 48 96; do
  for s in 16384 131072 1048576; do
    for prec in f32 f64; do
      if line="$("$bin" bench lti --backend gpu --states "$n" --samples "$s" --steps "$STEPS" --precision "$prec" 2>&1)"; then
        echo "$line" | tee -a "$out"
      else
        echo "n=$n S=$s $prec: skipped ($line)"
      fi
    done
  done
done

# Shipped studies: the closed-loop kernel (f64 and f32) and the batched CPU kernels, each
# beside the scalar reference, on the same sampled plants. LOOP_SAMPLES sets the Monte Carlo
# size (default 16384: enough lanes to fill a large GPU; the scalar reference on 16 cores
# takes ~4 s per citation controller per repetition).
LOOP_SAMPLES="${LOOP_SAMPLES:-16384}"
echo "== bench loop (samples = $LOOP_SAMPLES; JSON lines in $out.loop)"
for study in citation_altitude hexacopter_rotor_limits minimal; do
  for backend in gpu cpu; do
    "$bin" bench loop "studies/$study.toml" --backend "$backend" --samples "$LOOP_SAMPLES" \
      --repeats 2 | tee -a "$out.loop" || echo "$study $backend: failed"
  done
done

if command -v python3 >/dev/null 2>&1; then
  python3 - "$out" <<'PY'
import json, sys
rows = [json.loads(l) for l in open(sys.argv[1]) if l.startswith("{")]
if rows:
    a = rows[0]["adapter"]
    print(f"\nadapter: {a['name']} ({a['device_type']}, {a['backend']}, driver {a['driver']} {a['driver_info']})")
print(f"{'n':>3} {'S':>8} {'prec':>4} | {'gpu s-steps/s':>13} {'GFLOP/s':>8} {'e2e s-steps/s':>13} | {'cpu kernel':>11} {'naive':>9} | {'gpu/cpu':>7} | parity")
for r in rows:
    c, b = r["cpu_kernel"], r["baseline"]
    print(f"{r['states']:>3} {r['samples']:>8} {r['precision']:>4} | {r['sample_steps_per_s']:13.3e} {r['gflops']:8.1f} "
          f"{r['end_to_end_sample_steps_per_s']:13.3e} | {c['sample_steps_per_s']:11.3e} {b['sample_steps_per_s']:9.2e} | "
          f"{r['sample_steps_per_s'] / c['sample_steps_per_s']:7.1f} | {r['max_rel_diff']:.1e}")
PY
fi
