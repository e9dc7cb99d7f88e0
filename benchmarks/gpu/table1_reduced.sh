# Table 1 at reduced budgets on the GPU machine, raised one after another in one run: BUDGETS
# (default "3000"; e.g. "3000 10000"), JOBS (default 16 per-seed processes for the 16 host cores
# that step the C worlds; 30 runs all of them at once, so a time limit leaves them at about the
# same evaluation), T1 (the time limit of all of them together, default 530 s), OVERRIDES
# (KEY=VALUE for every run, e.g. "loop.checkpoint_every=500" so that T1 cuts off less), RUN_ONLY
# (e.g. "da_qd,rf_qd": only those variants and no tables; Vanilla-QD needs no GPU), SCRIPT (default
# table1.py; fallback.py runs its variants on Table 1's config, into the same run directory, e.g.
# SCRIPT=fallback.py RUN_ONLY=rf_qd_literal,rf_qd_fallback_recovery), SCRIPT_ARGS (the script's own
# options, e.g. SCRIPT=safety.py SCRIPT_ARGS="--settings table1 --variants refill,refill_retrain_1
# --seeds 10" RUNS_DIR=/tmp/runs/table1_table1_gpu). Each budget's
# tables and figures go to results_<budget>/ in $OUT/results.tgz, the run logs to
# $OUT/runs_<variant>.tar.xz (.gz where xz is missing).
# The runs stay in /tmp/runs on the machine: running the script again there with a larger budget
# extends them (a fresh machine starts them again; checkpoints are too large for $OUT).
# The logs are also packed every SNAPSHOT s (default 60) while the runs go on: a script stopped
# from outside before T1 still leaves its runs up to their last snapshot in $OUT, and
# $OUT/progress.txt each run's evaluations at every snapshot. Runs packed by an earlier run of the
# script and committed under RUNS_IN (default experiments/gpu_runs/, runs_<variant>.tar.*) are
# unpacked first; those finished at the last of BUDGETS are skipped (pack_runs.sh, unpack_runs).
# Table 1's tarballs at 10,000 evaluations (38 MB) are kept in commit a8429ed, not in the tree.
source benchmarks/gpu/prelude.sh
export XLA_PYTHON_CLIENT_PREALLOCATE=false
# every budget starts its runs' processes again: a shared compilation cache spares them (and a
# later run of the script) compiling the same programs again
export JAX_COMPILATION_CACHE_DIR=/tmp/jax_cache JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS=0
source benchmarks/gpu/pack_runs.sh
budgets=(${BUDGETS:-3000})
unpack_runs "${RUNS_IN:-experiments/gpu_runs}" "${budgets[-1]}"
start_snapshots
cd experiments
# timeout signals its whole process group, so the per-seed worker processes stop with it
timeout ${T1:-530} bash -c '
for budget in ${BUDGETS:-3000}; do
  echo "budget $budget from $(date +%T)"
  python3 ${SCRIPT:-table1.py} --jobs ${JOBS:-16} --budget $budget --tag _gpu --runs /tmp/runs --results $OUT/results_$budget ${RUN_ONLY:+--run-only $RUN_ONLY} $SCRIPT_ARGS $OVERRIDES 2>&1 | grep -v -i "warning\|warp" | tail -12
  echo "budget $budget done $(date +%T)"
done'
stop_snapshots
# every budget's tables and figures in one tarball
cd $OUT && if ls -d results_* >/dev/null 2>&1; then tar czf results.tgz results_* && rm -rf results_*; fi
pack_runs
ls -la $OUT
