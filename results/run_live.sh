#!/bin/sh
# The reported settings through the live stack on wall clock (not the eval harness): `dlo up --task T`,
# then N goals sent one after another with `dlo goal send` / `dlo goal wait` (each starts from where the last
# one ended: there is no reset over the bus), then `dlo down` and `dlo record plot` of the recording.
#   sh results/run_live.sh 3d 10            the first 10 goals of results/goals-3d.json, on test-0
#   sh results/run_live.sh 3d 20 9001       20 goals of the object --dlo-seed 9001 draws (dlo goals make
#                                           --dlo-seed 9001 --seed 9001), on that object
# Writes results/live-T[-random-SEED]/{goals.txt,run.png} (and goals.json for a drawn object).
set -e
task=${1:-2d}; count=${2:-10}; seed=${3:-}
case $task in 2d) port=7613;; 3d) port=7614;; *) port=7615;; esac  # a port per task: two can run side by side
C=tcp/127.0.0.1:$port
if [ -n "$seed" ]; then
  out=results/live-$task-random-$seed; object="--dlo-seed $seed"; goals=$out/goals.json
else
  out=results/live-$task; object=""; goals=results/goals-$task.json
fi
rm -rf "$out" && mkdir -p "$out"
if [ -n "$seed" ]; then
  .venv/bin/dlo goals make --task "$task" $object --count "$count" --seed "$seed" --out "$goals" > /dev/null
fi
.venv/bin/dlo up --task "$task" $object --connect $C --record-dir "$out/recordings" > /dev/null
ok=0; i=0
while [ $i -lt "$count" ]; do
  .venv/bin/dlo goal send "$goals" --index $i --connect $C > /dev/null
  if .venv/bin/dlo goal wait --connect $C --timeout-s 60 --quiet; then ok=$((ok + 1)); fi
  i=$((i + 1))
done
.venv/bin/dlo down --connect $C > /dev/null
{ echo "dlo up --task $task $object (wall clock): $ok/$count goals of $goals succeeded"
  .venv/bin/dlo record plot "$out/recordings/" --out "$out/run.png"; } | tee "$out/goals.txt"
rm -rf "$out/recordings"
