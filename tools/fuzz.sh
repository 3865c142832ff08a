#!/usr/bin/env bash
# Coverage-guided fuzzing of the firmware (firmware/fuzz, cargo-fuzz + libFuzzer, stable Rust).
#
#   tools/fuzz.sh [--time SECONDS | --runs N] [--install] [TARGET...]
#
# Runs each target (default: all of `cargo fuzz list`) with `cargo fuzz run -s none` from
# firmware/fuzz, one after the other, on its corpus firmware/fuzz/corpus/<target> (git-ignored;
# new inputs are added to it) plus the committed seeds firmware/fuzz/seeds/<target>, and prints
# one line per target: executions, exec/s, coverage (libFuzzer's `cov:` edges and `ft:`
# features of the final status line), corpus size (libFuzzer's, and the files in corpus/),
# crashes, wall time. The figures are parsed from libFuzzer's output (-print_final_stats=1); a
# figure that cannot be parsed is shown as "?" and fails the run.
#
#   --time SECONDS   run each target this long (default 60; -max_total_time)
#   --runs N         stop each target after N executions (-runs); with --time, whichever first
#   --install        install cargo-fuzz first if it is missing (a fresh CI machine)
#   --jobs N         run N targets at a time (default 1; each libFuzzer process uses one core)
#   --build-only     build the targets and stop (tools/test-all.sh builds before it tests)
#
# Exits 1 if a target crashed (a panic, a timeout or an out-of-memory: the artifact is named,
# reproduce with `cargo fuzz run -s none TARGET ARTIFACT`, minimise with
# `cargo fuzz tmin -s none TARGET ARTIFACT`), 2 on a usage, build or parse error.
# Full logs: firmware/fuzz/artifacts/logs/<target>.log.
#
# Minimised crashes, once understood, go to firmware/fuzz/regressions/<target>/ where
# `cargo test` in firmware/fuzz replays them without libFuzzer.
set -uo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
ROOT=$(pwd)
FUZZ="$ROOT/firmware/fuzz"
export CARGO_TERM_COLOR=never

time_s=""
runs=""
install=0
jobs=1
build_only=0
targets=()
usage() { sed -n '2,/^set -uo/p' "${BASH_SOURCE[0]}" | sed '$d; s/^# \{0,1\}//'; }
while [ $# -gt 0 ]; do
    case "$1" in
        --time) [ $# -ge 2 ] || { usage >&2; exit 2; }; time_s="$2"; shift 2 ;;
        --time=*) time_s="${1#--time=}"; shift ;;
        --runs) [ $# -ge 2 ] || { usage >&2; exit 2; }; runs="$2"; shift 2 ;;
        --runs=*) runs="${1#--runs=}"; shift ;;
        --install) install=1; shift ;;
        --jobs) [ $# -ge 2 ] || { usage >&2; exit 2; }; jobs="$2"; shift 2 ;;
        --jobs=*) jobs="${1#--jobs=}"; shift ;;
        --build-only) build_only=1; shift ;;
        -h|--help) usage; exit 0 ;;
        -*) echo "unknown option $1" >&2; usage >&2; exit 2 ;;
        *) targets+=("$1"); shift ;;
    esac
done
for v in "$time_s" "$runs" "$jobs"; do
    if [ -n "$v" ] && ! [[ "$v" =~ ^[0-9]+$ ]]; then
        echo "not a number: $v" >&2
        exit 2
    fi
done
if [ -z "$time_s" ] && [ -z "$runs" ]; then
    time_s=60
fi

if ! cargo fuzz --version >/dev/null 2>&1; then
    if [ "$install" = 1 ]; then
        echo "== installing cargo-fuzz"
        t0=$(date +%s)
        cargo install cargo-fuzz --locked || { echo "cargo install cargo-fuzz failed" >&2; exit 2; }
        echo "cargo-fuzz installed in $(( $(date +%s) - t0 )) s"
    else
        echo "cargo-fuzz is missing: cargo install cargo-fuzz (or tools/fuzz.sh --install)" >&2
        exit 2
    fi
fi

cd "$FUZZ"
all=$(cargo fuzz list 2>/dev/null) || { echo "cargo fuzz list failed in $FUZZ" >&2; exit 2; }
if [ ${#targets[@]} -eq 0 ]; then
    # shellcheck disable=SC2206
    targets=($all)
fi
for t in "${targets[@]}"; do
    if ! grep -qx "$t" <<<"$all"; then
        echo "unknown target $t (targets: $(echo $all))" >&2
        exit 2
    fi
done

echo "== building the fuzz targets (cargo fuzz build -s none)"
t0=$(date +%s)
mkdir -p "$FUZZ/artifacts/logs"
# One build for all targets: cargo fuzz run rebuilds nothing afterwards.
if ! cargo fuzz build -s none >"$FUZZ/artifacts/logs/build.log" 2>&1; then
    tail -40 "$FUZZ/artifacts/logs/build.log" >&2
    echo "build failed (firmware/fuzz/artifacts/logs/build.log)" >&2
    exit 2
fi
echo "built in $(( $(date +%s) - t0 )) s"
[ "$build_only" = 1 ] && exit 0
[ "$jobs" -ge 1 ] || { echo "--jobs must be at least 1" >&2; exit 2; }

limits=(-print_final_stats=1 -timeout=20)
[ -n "$time_s" ] && limits+=("-max_total_time=$time_s")
[ -n "$runs" ] && limits+=("-runs=$runs")

# Per-target libFuzzer flags. The parser's candidate buffer is one frame (280 bytes): 1 KiB
# inputs hold several frames and resynchronisations, and run 3 to 4 times faster than 4 KiB.
declare -A target_flags=([parser]="-max_len=1024")

# run_target T: fuzzes one target; writes its table row to $T.row, a crash line to $T.crash
# and a 1 to $T.bad (a figure that could not be parsed) under artifacts/logs/.
run_target() {
    local t=$1 corpus log rc secs execs rate status cov ft corp files artifact ncrash v t0 bad=0
    corpus="$FUZZ/corpus/$t"
    mkdir -p "$corpus" "$FUZZ/artifacts/$t"
    local dirs=("$corpus") flags
    [ -d "$FUZZ/seeds/$t" ] && dirs+=("$FUZZ/seeds/$t")
    log="$FUZZ/artifacts/logs/$t.log"
    # shellcheck disable=SC2206
    flags=("${limits[@]}" ${target_flags[$t]:-})
    echo "== $t: ${flags[*]:2}"
    t0=$(date +%s)
    cargo fuzz run -s none "$t" "${dirs[@]}" -- "${flags[@]}" >"$log" 2>&1
    rc=$?
    secs=$(( $(date +%s) - t0 ))
    execs=$(sed -n 's/^stat::number_of_executed_units: *\([0-9]*\).*/\1/p' "$log" | tail -1)
    rate=$(sed -n 's/^stat::average_exec_per_sec: *\([0-9]*\).*/\1/p' "$log" | tail -1)
    # The last status line (DONE, or the last one before a crash) carries the final coverage.
    status=$(grep -E '^#[0-9]+[[:space:]].*cov: [0-9]+ ft: [0-9]+' "$log" | tail -1)
    cov=$(sed -n 's/.* cov: \([0-9]*\) .*/\1/p' <<<"$status")
    ft=$(sed -n 's/.* ft: \([0-9]*\) .*/\1/p' <<<"$status")
    corp=$(sed -n 's/.* corp: \([0-9]*\)\/.*/\1/p' <<<"$status")
    files=$(find "$corpus" -type f | wc -l)
    artifact=$(sed -n 's/.*Test unit written to \(.*\)$/\1/p' "$log" | tail -1)
    ncrash=0
    if [ -n "$artifact" ] || grep -qE '^==[0-9]+== ERROR: libFuzzer|deadly signal' "$log"; then
        ncrash=1
        echo "$t: ${artifact:-(no artifact written; see $log)}" >"$FUZZ/artifacts/logs/$t.crash"
        grep -m1 -A1 "panicked at" "$log" | sed "s/^/    $t: /"
    elif [ $rc -ne 0 ]; then
        echo "$t: cargo fuzz run exited $rc without a crash report (see $log)" >&2
        tail -20 "$log" >&2
        bad=1
    fi
    for v in execs rate cov ft corp; do
        if [ -z "${!v}" ]; then
            printf -v "$v" '?'
            [ $ncrash = 0 ] && bad=1
        fi
    done
    (printf '%-12s %12s %9s %6s %7s %6s %7s %7s %6ss' "$t" "$execs" "$rate" "$cov" "$ft" "$corp" "$files" "$ncrash" "$secs"; echo) >"$FUZZ/artifacts/logs/$t.row"
    echo "$bad" >"$FUZZ/artifacts/logs/$t.bad"
}

for t in "${targets[@]}"; do
    rm -f "$FUZZ/artifacts/logs/$t".{row,crash,bad}
done
running=0
for t in "${targets[@]}"; do
    if [ "$running" -ge "$jobs" ]; then
        wait -n || true
        running=$((running - 1))
    fi
    run_target "$t" &
    running=$((running + 1))
done
wait
rows=()
crashed=()
bad=0
for t in "${targets[@]}"; do
    d="$FUZZ/artifacts/logs/$t"
    [ -f "$d.row" ] && rows+=("$(cat "$d.row")") || bad=1
    [ -f "$d.crash" ] && crashed+=("$(cat "$d.crash")")
    [ "$(cat "$d.bad" 2>/dev/null || echo 1)" = 0 ] || bad=1
done

echo
printf '%-12s %12s %9s %6s %7s %6s %7s %7s %7s\n' target executions exec/s cov ft corp files crashes time
for r in "${rows[@]}"; do echo "$r"; done
echo "(cov: edges covered, ft: features, corp: inputs in libFuzzer's corpus at the end, files: in"
echo " firmware/fuzz/corpus/<target> (the run's corpus plus every earlier run's); logs in firmware/fuzz/artifacts/logs/)"

if [ ${#crashed[@]} -gt 0 ]; then
    echo
    echo "CRASHES:"
    for c in "${crashed[@]}"; do echo "  $c"; done
    echo "reproduce: (cd firmware/fuzz && cargo fuzz run -s none TARGET ARTIFACT)"
    echo "minimise:  (cd firmware/fuzz && cargo fuzz tmin -s none TARGET ARTIFACT)"
    exit 1
fi
if [ $bad -ne 0 ]; then
    echo "some figures could not be parsed from libFuzzer's output" >&2
    exit 2
fi
exit 0
