#!/bin/sh
# The reported settings through the live stack on wall clock (not the eval harness): `dlo up --task T`,
# then the first N goals of results/goals-T.json sent one after another with `dlo goal send` / `dlo goal
# wait` (each starts from where the last one ended: there is no reset over the bus), then `dlo down` and
# `dlo record plot` of the recording. Writes results/live-T/{goals.txt,run.png}.
#   sh results/run_live.sh 3d 10
set -e
task=${1:-2d}; count=${2:-10}
out=results/live-$task; C=tcp/127.0.0.1:7613
rm -rf "$out" && mkdir -p "$out"
.venv/bin/dlo up --task "$task" --connect $C --record-dir "$out/recordings" > /dev/null
ok=0; i=0
while [ $i -lt "$count" ]; do
  .venv/bin/dlo goal send "results/goals-$task.json" --index $i --connect $C > /dev/null
  if .venv/bin/dlo goal wait --connect $C --timeout-s 60 --quiet; then ok=$((ok + 1)); fi
  i=$((i + 1))
done
.venv/bin/dlo down --connect $C > /dev/null
{ echo "dlo up --task $task (wall clock): $ok/$count goals of results/goals-$task.json succeeded"
  .venv/bin/dlo record plot "$out/recordings/" --out "$out/run.png"; } | tee "$out/goals.txt"
rm -rf "$out/recordings"
