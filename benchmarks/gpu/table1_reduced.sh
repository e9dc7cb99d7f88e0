# Table 1 at a reduced budget on the GPU machine (BUDGET, default 3000; JOBS, default 16 per-seed processes for the 16 host cores that step the C worlds; T1 the time limit); tables, figures and run files under $OUT.
# The runs stay in /tmp/runs on the machine: a later call on the same warm machine with a larger
# BUDGET extends them (a fresh machine starts them again; checkpoints are too large for $OUT).
source benchmarks/gpu/prelude.sh
export XLA_PYTHON_CLIENT_PREALLOCATE=false
date
cd experiments
timeout ${T1:-530} python3 table1.py --jobs ${JOBS:-16} --budget ${BUDGET:-3000} --tag _gpu --runs /tmp/runs --results $OUT/results 2>&1 | grep -v -i "warning\|warp" | tail -30
date
cd /tmp/runs && find . \( -name metrics.csv -o -name config.yaml -o -name seeds.yaml -o -name archive.npz \) | tar czf $OUT/runs_table1.tgz -T -
ls -la $OUT
