# The code on the GPU image's own jax: README command 1's run (the packaged quickstart config) and
# the test suite's fast tests (not `slow`) for TESTS seconds at most (default 180; then pytest is
# interrupted and reports the tests run so far), with WORKERS xdist workers (default 8 of the 16
# cores). Writes $OUT/train.txt (the run's files and its last logged row), $OUT/pytest.txt and
# $OUT/junit.xml (written on an interrupt too).
source benchmarks/gpu/prelude.sh
export XLA_PYTHON_CLIENT_PREALLOCATE=false JAX_COMPILATION_CACHE_DIR=/tmp/jax_cache JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS=0
date
timeout 120 python3 -m rfqd_jax.train --no-progress loop.run_dir=/tmp/quickstart 2>&1 | grep --line-buffered -v -i "warning\|warp" | tee $OUT/train.txt | tail -15
(ls /tmp/quickstart; head -1 /tmp/quickstart/metrics.csv; tail -1 /tmp/quickstart/metrics.csv) | tee -a $OUT/train.txt
date
timeout -s INT ${TESTS:-180} python3 -m pytest -q -m "not slow" -n ${WORKERS:-8} -p no:cacheprovider -rfE \
  --junitxml=$OUT/junit.xml 2>&1 | grep --line-buffered -v -i "warning\|warp" | tee $OUT/pytest.txt | tail -60
date
