#!/bin/bash
# Interleaved before/after throughput of two versions of this repository, one process at
# a time, rounds alternating: `sph-harness perf` on Taylor-Green (nx 128, 256) and the
# wavemaker (dp 0.04, 0.02), both schemes, numba on one thread, numba_parallel on two.
#
#   git worktree add /tmp/wt_before <commit>; git worktree add /tmp/wt_after HEAD
#   bash benchmarks/before_after.sh /tmp/wt_before /tmp/wt_after reports/before_after
#
# Each version runs under PYTHONPATH=<its worktree>, so its own harness and backends are
# imported. EXTRA_AFTER (e.g. "--set wall_guard=none") is added to the later version's
# wavemaker runs, to give both the same physics where a default changed in between.
set -u
before=$1; after=$2; out=$3
mkdir -p "$out"
export NUMBA_NUM_THREADS=2 OMP_NUM_THREADS=2
cd "$out"
for round in 1 2; do
  for ver in before after; do
    tree=$before; extra=""
    [ $ver = after ] && tree=$after && extra=${EXTRA_AFTER:-}
    PYTHONPATH=$tree python3 -m harness.cli perf taylor_green --backends numba,numba_parallel \
        --sizes 128,256 --schemes standard,corrected --steps 40 --repeat 2 --set threads=2 \
        --out ${ver}_tg_r$round --json --quiet --no-plots > ${ver}_tg_r$round.json
    # shellcheck disable=SC2086
    PYTHONPATH=$tree python3 -m harness.cli perf wavemaker --backends numba,numba_parallel \
        --sizes 0.04,0.02 --schemes standard,corrected --steps 100 --repeat 2 --set threads=2 \
        $extra --out ${ver}_wm_r$round --json --quiet --no-plots > ${ver}_wm_r$round.json
  done
done
