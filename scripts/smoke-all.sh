#!/bin/sh
# Every environment's smoke job with every method, one store each under DEST/<job>/<method>,
# with the code of the current directory: the before/after check that a change keeps archives
# bit-identical (compare the two trees with scripts/store_digest.py). One torch thread, so
# that the trainings do not depend on the machine's core count.
# Usage: scripts/smoke-all.sh DEST [PYTHON]
set -e
dest=$1
python=${2:-.venv/bin/python}
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
for job in maze-smoke ant-smoke kuka-smoke reacher-smoke; do
    for method in taxons taxo-n taxo-s nt ns pns rns rs; do
        "$python" -m taxons.cli start "jobs/$job.toml" --method "$method" \
            --store "$dest/$job/$method" --workers 2 --quiet --force > /dev/null
    done
done
