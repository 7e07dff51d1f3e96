#!/usr/bin/env bash
# Run `make test` from fresh clones N times in a row while another process keeps every core busy,
# with no reruns: the suite must not flake under load. Stops at the first red run.
#   tools/green-under-load.sh [RUNS=5] [REPO=.]
# Needs stress-ng (Debian: apt-get install stress-ng); without it a Python busy loop per core.
set -euo pipefail
runs="${1:-5}"
repo="$(cd "${2:-.}" && pwd)"
commit="$(git -C "$repo" rev-parse --short HEAD)"  # every run tests this commit, whatever lands meanwhile
cores="$(nproc)"
work="$(mktemp -d /tmp/rapid-green.XXXX)"
log="$work/summary.txt"

if command -v stress-ng >/dev/null; then
  stress-ng --cpu "$cores" --timeout 0 --quiet &
else
  for _ in $(seq "$cores"); do python3 -c "while True: pass" & done
fi
trap 'kill $(jobs -p) 2>/dev/null || true' EXIT

echo "commit $commit, $runs runs, $cores cores kept busy; logs in $work" | tee "$log"
for i in $(seq "$runs"); do
  clone="$work/run$i"
  git clone -q "$repo" "$clone" && git -C "$clone" checkout -q "$commit"
  start=$(date +%s)
  if (cd "$clone" && make test) >"$work/run$i.log" 2>&1; then result=green; else result=RED; fi
  took=$(( $(date +%s) - start ))
  summary="$(grep -E '[0-9]+ passed' "$work/run$i.log" | tail -1)"
  echo "run $i: $result in ${took} s: $summary (load $(cut -d' ' -f1 /proc/loadavg))" | tee -a "$log"
  [ "$result" = green ] || { echo "stopped at the first red run: $work/run$i.log"; exit 1; }
  rm -rf "$clone"
done
echo "$runs of $runs green in a row" | tee -a "$log"
