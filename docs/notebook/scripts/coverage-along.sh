#!/usr/bin/env bash
# A notebook script: the stores it names are issue 13's, on the machine that ran them; run it from the
# repository root where those stores are.
# The "coverage along the way" rows of docs/notebook/README.md (issue 13, archive-1000 and
# default-1000): each run's coverage at the generations given, from taxons status --json --at:
# archive-trained, the default (seed 0 is store/maze), NT and NS on the same seed.
at() { .venv/bin/taxons status "$1" --json $(for g in $2; do echo --at $g; done) | python3 -c "import json,sys; print(' / '.join(f\"{p['coverage']:.2f}\" for p in json.load(sys.stdin)['at']))"; }
A=store/archive-300/lin-archive/taxons; B=store/maze-baselines/maze
for s in 0 1 2 3 4; do
  G="300 500 700 1000"
  D=$B/taxons/seed-$s; [ "$s" = 0 ] && D=store/maze
  echo "| $s | ${G// / \/ } | $(at $A/seed-$s "$G") | $(at $D "$G") | $(at $B/nt/seed-$s "$G") | $(at $B/ns/seed-$s "$G") |"
done
