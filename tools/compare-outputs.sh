#!/usr/bin/env bash
# Byte-compares the deterministic outputs of two sim-bridge binaries (a re-arrangement must not
# change a byte): the scenario JSON, per-tick CSV and SVG of both scenarios on both plants, a
# fixed sweep (CSV, summary JSON, plots), the mission report, and the log tools (stats text and
# JSON, dump text/CSV/JSON, plot SVG) on one tlog recorded by the new binary. Wall-clock fields
# (wall_seconds, real_time_factor, runs_per_s, ...) are masked in the JSON before comparing;
# everything else is compared with cmp.
#
# Usage: tools/compare-outputs.sh OLD_BINARY NEW_BINARY [WORK_DIR]
# Exit 0 when every output is byte-identical, 1 otherwise (the differing files are named).
set -euo pipefail
[ $# -ge 2 ] || { sed -n '2,/^set -euo/p' "$0" | sed '$d; s/^# \{0,1\}//'; exit 2; }
old=$(realpath "$1")
new=$(realpath "$2")
work=${3:-$(mktemp -d)}
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
mkdir -p "$work/old" "$work/new"

# A tlog for the log tools (its timestamps are wall clock, so both binaries read the same one).
"$new" sitl --quiet --speed max --duration 5 --log "$work/tlog" --gcs 0 --api 0 >/dev/null
exec 3>&2 2>"$work/stderr.log" # the log tools report on stderr what they read
trap 'echo "a command failed: see $work/stderr.log" >&3' ERR

run() { # run SIDE NAME ARGS...: stdout to SIDE/NAME; @ in ARGS becomes SIDE's folder
    local side=$1 name=$2 bin
    shift 2
    bin=$([ "$side" = old ] && echo "$old" || echo "$new")
    "$bin" "${@//@/$work/$side}" >"$work/$side/$name"
}
for side in old new; do
    for plant in paper rigid; do
        for sc in helix rest-to-rest; do
            run $side "$sc-$plant.json" scenario "$sc" --plant $plant --compare --json
            run $side "$sc-$plant.txt" scenario "$sc" --plant $plant --csv "@/$sc-$plant.csv" \
                --plot "@/$sc-$plant.svg"
        done
    done
    run $side sweep.json sweep helix --runs 6 --seed 3 --vary mass=uniform:-20%,20% \
        --vary disturbance=uniform:0,1 --controller robust,ida-pbc --quiet --json \
        --out "@/sweep.csv" --plot-dir "@/sweep-plots" --map mass,disturbance --threads 2
    run $side mission.json mission square --json
    run $side stats.txt log stats "$work/tlog/sitl.tlog"
    run $side stats.json log stats --json "$work/tlog/sitl.tlog"
    for fmt in text csv json; do
        run $side "dump.$fmt" log dump --format $fmt "$work/tlog/sitl.tlog"
    done
    run $side plot.txt log plot "$work/tlog/sitl.tlog" --out "@/flight.svg"
done

mask() { # wall-clock figures and the run folder differ by nature
    sed -E -e 's/"(wall_seconds|real_time_factor|runs_per_second|flights_per_second)": *[-0-9.eE+]+/"\1": 0/g' \
        -e 's/simulated in [0-9.]+ s wall \([0-9.]+x real time\)/simulated in WALL/' "$1" |
        sed "s#$work/\(old\|new\)#WORK#g"
}
bad=0
count=0
while IFS= read -r f; do
    rel=${f#"$work/old/"}
    count=$((count + 1))
    if [ ! -f "$work/new/$rel" ]; then
        echo "only in old: $rel"
        bad=1
    elif ! cmp -s <(mask "$f") <(mask "$work/new/$rel"); then
        echo "differs: $rel"
        bad=1
    fi
done < <(find "$work/old" -type f | sort)
echo "$count outputs compared ($work)"
[ $bad = 0 ] && echo "all byte-identical (wall-clock fields masked)"
exit $bad
