#!/usr/bin/env bash
# The GPU measurements of docs/PERFORMANCE.md in one call of the device tool (README of
# /work/.library/device): Warp from the CUDA-only archive, data from .carry/data (made with
# `python scripts/bench_scenes.py --prepare .carry/data` plus the Frank Slide .asc files).
#   carry: [".carry"]; command: bash scripts/gpu_bench.sh
# SIZES, SCENES, SNAPSHOT_SCENES, BREAKDOWN_SIZES narrow the parts (BREAKDOWN_ARGS=--graph: in graphs too); F64=0 skips the float64 kernels.
# PARTS picks what runs (default kernels scenes ensemble, about 8 minutes): PARTS=ensemble bash scripts/gpu_bench.sh
#   sweep:     the Hsiaolin-size run at other CUDA block sizes (BLOCK_DIMS, default "128 512")
#   options:   the Hsiaolin-size run and 4096^2 kernels under other Warp module options (OPTION_SETS)
#   check:     scripts/gpu_check.py (CUDA against the CPU in float64 on the chute, the references from
#              .carry/gpu_check_reference.npz) under OPTION_SETS
#   snapshots: Colima with a snapshot every 10 s, written in the foreground and in the background
#   baseline:  the kernel and scene benchmarks of an older tree in .carry/base/base.tar.xz (made with
#              `git archive COMMIT kernels warpflow dem scripts pyproject.toml | xz > .carry/base/base.tar.xz`),
#              in the same call, for ratios on the same card
set -u
PARTS=${PARTS:-kernels scenes ensemble}
part() { case " $PARTS " in *" $1 "*) return 0 ;; *) return 1 ;; esac; }
mkdir -p /tmp/site && xz -dc .carry/*.tar.xz | tar -xf - -C /tmp/site
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1
[ -f .carry/data/colima/colima_5m_epsg32613.npy.xz ] && xz -dkf .carry/data/colima/colima_5m_epsg32613.npy.xz  # 1.5 MB instead of 3.2 MB in the carry
for f in .carry/data/frankslide/*.asc.xz; do [ -f "$f" ] && xz -dkf "$f"; done  # 0.1 MB instead of 0.6 MB
OUT=${OUT:-/tmp/out}
mkdir -p "$OUT"
nvidia-smi --query-gpu=name,memory.total,clocks.max.memory --format=csv | tee "$OUT/gpu.txt"
git rev-parse HEAD 2>/dev/null | tee -a "$OUT/gpu.txt"
part kernels && python3 scripts/bench_kernels.py --device cuda --models granular full --precision float32 ${SIZES:+--sizes $SIZES} \
    --csv "$OUT/kernels_f32.csv" 2>&1 | grep -v '^Warp\|^Module' | tee "$OUT/kernels_f32.txt"
part kernels && [ "${F64:-1}" = 1 ] && python3 scripts/bench_kernels.py --device cuda --models granular full --precision float64 \
    --sizes ${F64_SIZES:-1024 2048 4096} --csv "$OUT/kernels_f64.csv" 2>&1 | grep -v '^Warp\|^Module' | tee "$OUT/kernels_f64.txt"
part scenes && python3 scripts/bench_scenes.py --device cuda --data .carry/data --scenes ${SCENES:-chute frank hsiaolin colima} \
    --active-region-check 20 --maps "$OUT/maps" --json "$OUT/scenes.json" 2>&1 | grep -v '^Warp\|^Module' | tee "$OUT/scenes.txt"
# members per hour, batched against one after another (docs/PERFORMANCE.md "Ensembles")
part ensemble && python3 scripts/bench_ensemble.py --device cuda --data .carry/data --members 16 --hsiaolin-models granular full \
    --json "$OUT/ensemble.json" --csv "$OUT/ensemble.csv" 2>&1 | grep -v '^Warp\|^Module' | tee "$OUT/ensemble.txt"
part breakdown && python3 scripts/bench_breakdown.py --device cuda --sizes ${BREAKDOWN_SIZES:-1024 4096} --models granular full ${BREAKDOWN_ARGS:-} \
    --csv "$OUT/breakdown.csv" 2>&1 | grep -v '^Warp\|^Module' | tee "$OUT/breakdown.txt"
# CUDA block size (WARPFLOW_CUDA_BLOCK_DIM, default 256) on the Hsiaolin-size run: BLOCK_DIMS="64 128 512"
if part sweep; then
    for bd in ${BLOCK_DIMS:-128 512}; do
        WARPFLOW_CUDA_BLOCK_DIM=$bd python3 scripts/bench_scenes.py --device cuda --data .carry/data --scenes hsiaolin \
            --json "$OUT/sweep_$bd.json" 2>&1 | grep -v '^Warp\|^Module' | sed "s/^/block $bd: /" | tee -a "$OUT/sweep.txt"
    done
fi
# Warp module options of the solver kernels (WARPFLOW_CUDA_OPTIONS, JSON; sets separated by '|')
# on the Hsiaolin-size run (OPTION_SCENES; OPTION_CHECK: the active-region check's seconds) and the
# 4096^2 full-model kernels, and the Hsiaolin maps against those of the scenes part (CUDA fast math,
# the default: OPTION_SETS='{"fast_math": false}' gives the IEEE runs): OPTION_SETS='{"fast_math": true}|{"cuda_max_registers": 64}'
if part options; then
    IFS='|' read -r -a sets <<< "${OPTION_SETS:-{\"fast_math\": true\}}"
    for o in "${sets[@]}"; do
        WARPFLOW_CUDA_OPTIONS=$o python3 scripts/bench_scenes.py --device cuda --data .carry/data --scenes ${OPTION_SCENES:-hsiaolin} \
            --maps /tmp/maps_options ${OPTION_CHECK:+--active-region-check $OPTION_CHECK} 2>&1 | grep -v '^Warp\|^Module' | sed "s/^/$o: /" | tee -a "$OUT/options.txt"
        WARPFLOW_CUDA_OPTIONS=$o python3 scripts/bench_kernels.py --device cuda --models full --precision float32 \
            --sizes ${OPTION_SIZES:-4096} 2>&1 | grep -v '^Warp\|^Module' | sed "s/^/$o: /" | tee -a "$OUT/options.txt"
        # the final and maximum depths against those of the scenes part (Warp's default options)
        [ -f "$OUT/maps/hsiaolin.npz" ] && python3 -c "
import numpy as np; a = np.load('$OUT/maps/hsiaolin.npz'); b = np.load('/tmp/maps_options/hsiaolin.npz')
for k in ('deposit_depth', 'max_depth'):
    print('$o: hsiaolin', k, 'rel L1 against default options', float(np.abs(a[k] - b[k]).sum() / np.abs(a[k]).sum()))
" | tee -a "$OUT/options.txt"
    done
fi
# CUDA against the CPU (float64) on the chute, granular and full model, under the OPTION_SETS too
if part check; then
    IFS='|' read -r -a sets <<< "${OPTION_SETS:-}"
    # the CPU float64 references come from this machine's carry (the CUDA-only Warp has no CPU compiler):
    # python scripts/gpu_check.py --models granular full --write-reference .carry/gpu_check_reference.npz
    python3 scripts/gpu_check.py --models granular full --reference .carry/gpu_check_reference.npz \
        --cuda-options '' "${sets[@]}" --out "$OUT/gpu_check.json" \
        2>&1 | grep -v '^Warp\|^Module' | tee "$OUT/gpu_check.txt"
fi
part snapshots && python3 scripts/bench_scenes.py --device cuda --data .carry/data --scenes ${SNAPSHOT_SCENES:-colima hsiaolin} \
    --snapshot-check 10 --snapshot-dir /tmp/snapshots --json "$OUT/snapshots.json" 2>&1 | grep -v '^Warp\|^Module' \
    | tee "$OUT/snapshots.txt"
if part baseline && [ -f .carry/base/base.tar.xz ]; then
    mkdir -p /tmp/base && xz -dc .carry/base/base.tar.xz | tar -xf - -C /tmp/base
    base_data=$PWD/.carry/data
    (cd /tmp/base && PYTHONPATH=/tmp/site:/tmp/base python3 scripts/bench_kernels.py --device cuda --models granular full \
        --precision float32 --sizes ${SIZES:-256 1024 4096} --csv "$OUT/base_kernels_f32.csv" 2>&1 | grep -v '^Warp\|^Module' \
        | tee "$OUT/base_kernels_f32.txt")
    (cd /tmp/base && PYTHONPATH=/tmp/site:/tmp/base python3 scripts/bench_scenes.py --device cuda --data "$base_data" \
        --scenes chute frank hsiaolin --json "$OUT/base_scenes.json" 2>&1 | grep -v '^Warp\|^Module' \
        | tee "$OUT/base_scenes.txt")
fi
