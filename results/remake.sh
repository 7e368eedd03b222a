#!/bin/bash
# Re-make committed runs on this machine, each as it was made (issue 26: a run made on another processor does
# not re-run here to the last digit; results/README.md, "Re-running a result exactly"). Run from a clean checkout's
# root with `python -m services.cli` of that checkout (not .venv/bin/dlo, which runs the tree it was installed from).
#   DIR@0,1,3   a sweep: delete those object runs and re-run the sweep's recorded dlo sweep command (a sweep makes
#               only what its folder lacks)
#   DIR         a dlo eval run: re-run as it ran, from its summary's parameters (--config DIR/summary.json, with
#               the task, method, goals, --sequence and --workers of its recorded command), whatever the
#               defaults have become since
# e.g.  sh results/remake.sh results/sweep-3d-sequence@0,1 results/control-2d-wls
set -e
for a in "$@"; do
  d=${a%@*}
  if [ "$a" != "$d" ]; then
    for k in $(echo "${a#*@}" | tr , ' '); do rm -rf "$d"/runs/*/obj-"$k"; done
    args=$(git show HEAD:"$d"/summary.json | python3 -c "import json,sys;print(json.load(sys.stdin)['command'][4:])")
    rm -f "$d"/summary.json
  else
    args=$(python3 - "$d" <<'PY'
import json, shlex, sys
d = sys.argv[1]
s = json.load(open(f"{d}/summary.json"))
a = shlex.split(s["command"])[2:]
keep = ["--task", s["task"], "--method", s["method"], "--goals", s["goals"]]
if "--sequence" in a:
    keep.append("--sequence")
if "--workers" in a:
    keep += ["--workers", a[a.index("--workers") + 1]]
print(shlex.join(["eval", *keep, "--config", f"{d}/summary.json", "--quiet", "--out", d]))
PY
)
  fi
  echo "$(date +%H:%M:%S) $a: dlo $args"
  eval ".venv/bin/python -m services.cli $args"
done
