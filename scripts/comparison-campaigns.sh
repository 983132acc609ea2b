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
set -uo pipefail
cd "$(dirname "$0")/.."
taxons=.venv/bin/taxons
lane() {
    local n=$1
    shift
    for file in "$@"; do
        echo "$(date -u +%FT%TZ) lane $n: $file" >> "store/comparison-lane-$n.log"
        nice -n 19 "$taxons" campaign "jobs/campaigns/$file" \
            >> "store/comparison-lane-$n.log" 2>&1
        echo "$(date -u +%FT%TZ) lane $n: $file exit $?" >> "store/comparison-lane-$n.log"
    done
}
mkdir -p store
# nice alone does not yield to a shell's work where the kernel groups processes by session
# (autogroup): lower the whole group too
if [ -w /proc/self/autogroup ]; then echo 19 > /proc/self/autogroup; fi
lane 1 comparison-kuka-confirm.toml comparison-kuka-ablations.toml &
lane 2 comparison-maze-baselines.toml comparison-ant-baselines.toml \
    comparison-kuka-baselines.toml &
wait
