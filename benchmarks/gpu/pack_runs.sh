# Sourced by table1_reduced.sh: packs the run logs under $RUNS_DIR (default /tmp/runs/table1_gpu)
# into $OUT, one file per variant, while the runs go on and once they stop.
#
# Each variant's logs and archives (10 seeds x 10,000 rows, ~35 MB of CSV; ~10 MB packed) go to
# $OUT/runs_<variant>.tar.xz (.gz where xz is missing): unpacked beside the other variants' runs on
# another machine, table1.py there finds the runs finished. Checkpoints stay behind (too large to
# copy). Each file is written
# beside and then renamed, so a stop mid-pack leaves the last whole one; each pack appends every
# run's evaluation count to $OUT/progress.txt (the pace of the runs side by side).
# With COMPACT_EVERY=N the packs hold compact_runs.py's copies instead (every N-th row and the last
# of the columns in COMPACT_COLUMNS, default compact_runs.py's; ~1 MB a variant): small enough to
# commit, and unpack_runs takes them as it takes full logs.
RUNS_DIR=${RUNS_DIR:-/tmp/runs/table1_gpu}
PACK_HERE=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
# xz in 4 MiB blocks on every core, where this xz can: one pack of 10 runs took 34 s on one core
# of a 16-core GPU host, time that the end of a time-limited script must leave it; 2.8x faster on 2 cores
if command -v xz >/dev/null; then
  pack=J ext=xz
  xz -T0 --block-size=4MiB </dev/null >/dev/null 2>&1 && export XZ_OPT=${XZ_OPT:--T0 --block-size=4MiB}
else
  pack=z ext=gz
fi

pack_runs() {
  [ -d "$RUNS_DIR" ] || return 0
  echo "$(date +%T) $(cd "$RUNS_DIR" && for log in */seed*/metrics.csv; do [ -e "$log" ] && echo -n "${log%/metrics.csv}=$(($(wc -l <"$log") - 1)) "; done)" >>"$OUT/progress.txt"
  local dir variant src=$RUNS_DIR
  if [ -n "${COMPACT_EVERY:-}" ]; then
    src=$(mktemp -d)
    python3 "$PACK_HERE/compact_runs.py" "$RUNS_DIR" "$src" --every "$COMPACT_EVERY" ${COMPACT_COLUMNS:+--columns "$COMPACT_COLUMNS"} \
      || { rm -rf "$src"; return 1; }
  fi
  for dir in "$src"/*/; do
    [ -d "$dir" ] || continue  # no variant yet: the pattern itself
    variant=$(basename "$dir")
    # the runs append to their logs meanwhile: tar then takes each log as far as it had read it and
    # exits 1 ("file changed as we read it"), which keeps the pack; 2 and above are failures
    (cd "$src" && find "$variant" \( -name metrics.csv -o -name config.yaml -o -name seeds.yaml -o -name archive.npz \) \
      | tar c${pack}f "$OUT/runs_$variant.part" --warning=no-file-changed -T -
     [ $? -le 1 ] && mv "$OUT/runs_$variant.part" "$OUT/runs_$variant.tar.$ext")
  done
  [ "$src" = "$RUNS_DIR" ] || rm -rf "$src"
}

# unpack_runs DIR BUDGET: the runs_<variant>.tar.* that an earlier run of the script packed, committed
# in DIR (experiments/gpu_runs/), into $RUNS_DIR, keeping the runs finished at BUDGET: the
# scripts skip those, so the seeds of a variant can be made over several runs of the script (5 in
# one, the other 5 in the next). An unfinished run is dropped: its checkpoints were not packed.
# A run this machine already holds (from an earlier run of the script here) stays as it is: the
# tarballs were packed from it, so it is as far along, and its checkpoints let it go on (an older
# tarball unpacked over it would drop finished runs).
unpack_runs() {
  local f carried
  carried=$(mktemp -d)
  for f in "$1"/runs_*.tar.*; do
    [ -e "$f" ] && tar xf "$f" -C "$carried"
  done
  python3 -c "
import shutil, sys
from pathlib import Path
sys.path.insert(0, 'experiments')
from common import finished
carried, runs_dir, budget = Path(sys.argv[1]), Path(sys.argv[2]), int(sys.argv[3])
for path in sorted(carried.glob('*/*')):  # seed directories, and a batch's seeds.yaml and config.yaml
    here = runs_dir / path.relative_to(carried)
    if path.is_dir():
        keep = not here.exists() and finished(path, budget)
        print(('on this machine already, kept: ' if here.exists() else
               'carried, finished: ' if keep else 'carried, unfinished, dropped: ') + str(here))
    else:
        keep = not here.exists()
    if keep:
        here.parent.mkdir(parents=True, exist_ok=True)
        shutil.move(path, here)
" "$carried" "$RUNS_DIR" "$2"
  rm -rf "$carried"
}

# a pack every SNAPSHOT s (default 60) in the background; TERM ends the loop between packs (a
# pack under way finishes first), so stop_snapshots leaves no two packs at once
start_snapshots() {
  (trap exit TERM; while true; do sleep "${SNAPSHOT:-60}" & wait $!; pack_runs; done) &
  snapshots=$!
}

stop_snapshots() {
  kill "$snapshots" && wait "$snapshots"
}
