#!/usr/bin/env bash
# Issue 60's campaigns in the order that informs most per core-hour, in two lanes of one run
# each (one core a lane, niced so that interactive work on the machine comes first):
#   lane 1: the kuka's confirmation seeds (TAXONS, NT, NS on seeds 3-7), then its ablations;
#   lane 2: the maze's random baselines (minutes a run), the ant's, then the kuka's.
# Each campaign skips finished runs and resumes unfinished ones, so running this again (in a
# new session, on the same machine) carries on. Logs: STORE/logs/ of each campaign, and
# store/comparison-lane-N.log.
# Run from a worktree with a venv of its own, so that edits to the checkout you work in do not
# change the campaigns' code: git worktree add ../campaign-wt && cd ../campaign-wt &&
# scripts/setup-venv && nohup scripts/comparison-campaigns.sh &
# With --one-lane, one run at a time on every core's evaluators instead (--parallel 1
# --workers-per-run 2, the same stores: a run's results do not depend on its worker count),
# in the same order of campaigns: on 2 cores a kuka run then takes some 3-4 hours, not 10.
set -uo pipefail
cd "$(dirname "$0")/.."
taxons=.venv/bin/taxons
# the runs whose digests the results keep are done, whether or not this machine has their stores
kept=(--kept docs/results/maze-comparison-1000/runs --kept docs/results/ant-comparison-500/runs)
one=()
if [ "${1:-}" = "--one-lane" ]; then one=(--parallel 1 --workers-per-run "$(nproc)"); fi
lane() {
    local n=$1
    shift
    for file in "$@"; do
        echo "$(date -u +%FT%TZ) lane $n: $file" >> "store/comparison-lane-$n.log"
        nice -n 19 "$taxons" campaign "jobs/campaigns/$file" "${kept[@]}" "${one[@]}" \
            >> "store/comparison-lane-$n.log" 2>&1
        echo "$(date -u +%FT%TZ) lane $n: $file exit $?" >> "store/comparison-lane-$n.log"
    done
}
mkdir -p store
# nice alone does not yield to a shell's work where the kernel groups processes by session
# (autogroup): lower the whole group too
if [ -w /proc/self/autogroup ]; then echo 19 > /proc/self/autogroup; fi
if [ ${#one[@]} -gt 0 ]; then
    lane 1 comparison-kuka-confirm.toml comparison-maze-baselines.toml \
        comparison-ant-baselines.toml comparison-kuka-ablations.toml comparison-kuka-baselines.toml
    exit
fi
lane 1 comparison-kuka-confirm.toml comparison-kuka-ablations.toml &
lane 2 comparison-maze-baselines.toml comparison-ant-baselines.toml \
    comparison-kuka-baselines.toml &
wait
