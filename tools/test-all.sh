#!/usr/bin/env bash
# Runs every test of the project: lints and the structure rules, the Rust workspace (unit,
# closed-loop, CLI, dialect, HIL under QEMU), the fuzz targets' regressions and a short fuzz
# smoke (firmware/fuzz, cargo-fuzz), the Python end-to-end tests (pymavlink, MAVSDK, MAVProxy
# against real SITL processes, then against the two board images in QEMU), and a smoke of the
# report commands. Python runs in a virtual environment it makes itself (.venv, git-ignored)
# from tests/python/requirements.txt (and requirements-mavproxy.txt, without its dependencies).
#
# Usage: tools/test-all.sh [--quick]     (from anywhere; needs cargo, rustup and python3;
#                                         installs the thumbv7em target, cargo-nextest and
#                                         cargo-fuzz if missing, and QEMU when run as root)
#   --quick   the inner-loop tier: formatting, the structure check and the Rust workspace
#             without the QEMU tests (no Python, no HIL, no fuzzing, no report smokes)
#
# How it is fast: everything is compiled once (one release build of the binaries and one test
# build of the workspace up front; the board images and the fuzz targets during the first
# round of tests, niced), then the independent stages run side by side: the Rust tests
# (cargo-nextest; the QEMU tests one at a time in their own test group,
# .config/nextest.toml), the Python SITL suite (pytest-xdist, each SITL on free ports), the
# fuzzing and the report smokes; the two Python HIL stages run one after the other (each QEMU
# takes a core), with no compile beside them but the fuzz targets'.
# Each stage's output goes to target/test-all/<stage>.log; the log of a stage that fails is
# printed, and a table of every stage's time (and the machine's CPU use meanwhile) ends it.
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$repo"
export CARGO_TERM_COLOR=never

quick=0
for arg in "$@"; do
    case "$arg" in
        --quick) quick=1 ;;
        -h|--help) sed -n '2,/^set -euo/p' "${BASH_SOURCE[0]}" | sed '$d; s/^# \{0,1\}//'; exit 0 ;;
        *) echo "tools/test-all.sh: unknown argument '$arg' (try --help)" >&2; exit 2 ;;
    esac
done

logs="$repo/target/test-all"
rm -rf "$logs"
mkdir -p "$logs"
t_start=$(date +%s)
times=()
failed=()

# cpu_now: the machine's busy and total CPU time since boot [jiffies, all cores].
cpu_now() {
    awk '/^cpu /{print $2+$3+$4+$7+$8+$9, $2+$3+$4+$5+$6+$7+$8+$9}' /proc/stat
}
# stage NAME CMD...: runs CMD in the foreground, its output in $logs/NAME.log.
stage() {
    local name=$1 t0 c0 rc
    shift
    t0=$(date +%s)
    c0=$(cpu_now)
    echo "== $name"
    if "$@" >"$logs/$name.log" 2>&1; then rc=0; else rc=$?; fi
    finish "$name" "$rc" "$t0" "$c0"
}
# finish NAME RC T0 "BUSY0 TOTAL0" [END_FILE]: records the stage's time and how busy the whole
# machine was meanwhile (all cores; stages that overlap share it), up to now or to the
# "T1 BUSY1 TOTAL1" in END_FILE; prints the log's tail on failure.
finish() {
    local name=$1 rc=$2 t0=$3 c0=($4) end c1 busy
    if [ -n "${5:-}" ] && [ -s "$5" ]; then end=($(cat "$5")); else end=($(date +%s) $(cpu_now)); fi
    c1=("${end[1]}" "${end[2]}")
    busy=$(( (c1[1] - c0[1]) > 0 ? 100 * (c1[0] - c0[0]) / (c1[1] - c0[1]) : 0 ))
    times+=("$(printf '%-22s %5ss  cpu %3s%%  %s' "$name" "$(( end[0] - t0 ))" "$busy" "$([ "$rc" = 0 ] && echo ok || echo "FAILED ($rc)")")")
    if [ "$rc" != 0 ]; then
        failed+=("$name")
        echo "---- $name failed (exit $rc); the end of $logs/$name.log:"
        tail -n 120 "$logs/$name.log"
        echo "----"
    fi
}
# Background stages: bg NAME CMD... starts it; wait_for NAME... waits for those named (and
# records their times), wait_bg for all that are still running.
declare -A bg_pid=() bg_start=() bg_cpu=()
bg() {
    local name=$1
    shift
    echo "== $name (in the background)"
    # The stage's own end (time and CPU), not when it is waited for.
    ( if "$@" >"$logs/$name.log" 2>&1; then rc=0; else rc=$?; fi
      echo "$(date +%s) $(cpu_now)" >"$logs/.$name.end"
      exit "$rc" ) &
    bg_pid[$name]=$!
    bg_start[$name]=$(date +%s)
    bg_cpu[$name]=$(cpu_now)
}
wait_for() {
    local name rc
    for name in "$@"; do
        [ -n "${bg_pid[$name]:-}" ] || continue
        if wait "${bg_pid[$name]}"; then rc=0; else rc=$?; fi
        finish "$name" "$rc" "${bg_start[$name]}" "${bg_cpu[$name]}" "$logs/.$name.end"
        unset "bg_pid[$name]"
    done
}
wait_bg() {
    wait_for "${!bg_pid[@]}"
}
# failed_any NAME...: whether one of these stages failed.
failed_any() {
    local f n
    for f in "${failed[@]}"; do
        for n in "$@"; do [ "$f" = "$n" ] && return 0; done
    done
    return 1
}
report() {
    echo
    echo "== stage times (wall clock; background stages overlap) and the machine's CPU use meanwhile"
    printf '%s\n' "${times[@]}" | tee "$logs/times.txt"
    echo "total                  $(( $(date +%s) - t_start ))s" | tee -a "$logs/times.txt"
}

# ------------------------------------------------------------------ what a fresh machine lacks
rustup target add thumbv7em-none-eabihf >/dev/null 2>&1 || true
if [ $quick = 0 ] && ! command -v qemu-system-arm >/dev/null 2>&1; then
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
        apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends qemu-system-arm >/dev/null
    else
        echo "error: qemu-system-arm is missing (Debian: apt-get install qemu-system-arm)" >&2
        exit 1
    fi
fi
if ! cargo nextest --version >/dev/null 2>&1; then
    echo "== installing cargo-nextest"
    cargo install cargo-nextest --locked
fi

venv="$repo/.venv"
py="$venv/bin/python"
python_env() {
    # Debian's Chromium for the web view's browser test (tests/python/test_web.py skips
    # without it), beside the pip installs.
    if ! command -v chromium >/dev/null 2>&1 && [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
        export DEBIAN_FRONTEND=noninteractive
        apt-get install -y -qq --no-install-recommends chromium >/dev/null 2>&1 ||
            { apt-get update -qq && apt-get install -y -qq --no-install-recommends chromium >/dev/null; }
    fi
    [ -x "$py" ] || python3 -m venv "$venv"
    "$py" -m pip install --quiet --disable-pip-version-check -r tests/python/requirements.txt
    "$py" -m pip install --quiet --disable-pip-version-check --no-deps -r tests/python/requirements-mavproxy.txt
}
[ $quick = 1 ] || bg python-env python_env

# ------------------------------------------------------------------ build everything once
stage lint bash -c 'cargo fmt --all -- --check && python3 tools/check-structure.py'
if [ $quick = 1 ]; then
    stage build-tests cargo nextest run --workspace --all-targets --no-run
    stage rust-tests cargo nextest run --workspace --all-targets --profile quick
    report
    [ ${#failed[@]} -eq 0 ] || { echo "FAILED: ${failed[*]}" >&2; exit 1; }
    exit 0
fi
stage build-release cargo build --release --workspace --bins
stage build-tests cargo nextest run --workspace --all-targets --no-run
# What only rounds 2 and 3 need is built while round 1 runs (niced: round 1's wall-clock flows
# keep the CPU they need; a compile only gets slower). The test build stays up front: built
# niced beside the SITL suite (measured), it finished 261 s after the suite, no sooner, and
# the suite's 60 s helix flow missed its figure once under it.
bg build-boards nice -n 15 bash tools/build-board.sh -q
bg build-fuzz nice -n 15 bash -c 'bash tools/fuzz.sh --install --build-only && cd firmware/fuzz && cargo test -q --no-run'
wait_for python-env
if failed_any build-release build-tests python-env; then
    wait_bg
    report
    echo "FAILED: ${failed[*]} (nothing tested: a build failed)" >&2
    exit 1
fi

# The pymavlink module of the SMH dialect, generated once for every pytest process.
stage dialect bash -c "PYTHON='$py' bash tools/gen_pymavlink.sh '$logs/dialect'"
export SMH_PYMAVLINK_DIALECT="$logs/dialect/smh.py"
export SIM_BRIDGE="$repo/target/release/sim-bridge"
export LOSSY_RELAY="$repo/target/release/lossy-relay"
# Built by the release build (workspace features); `cargo run -p smh-dialect` from a test would
# resolve other features and rebuild the dialect while the other stages run.
export SMH_EMIT_FRAMES="$repo/target/release/emit_smh_frames"

# ------------------------------------------------------------------ the stages, side by side
# Three rounds, each of stages that can share the 2 cores: (1) the Python SITL suite (wall-clock
# flows, first call on the CPU) beside the Rust tests but the QEMU ones (niced: they only get
# slower); (2) the two Python HIL stages, one board after the other (each QEMU keeps most of
# a core busy), only the fuzz build going on niced beside them; (3) the Rust QEMU tests,
# beside the fuzzing and the report smokes (niced).
# A failed flow is run again, up to twice (pytest-rerunfailures; the reruns are listed in the
# stage's log): these are wall-clock flows on a shared 2-core machine, and a late UDP reply
# under load is not a regression. A flow that fails three times fails the stage.
pytest=("$py" -m pytest -q -p no:cacheprovider --reruns 2 --reruns-delay 2 -rR --durations=15)
# Its SITLs' logs stay in $logs/pytest-sitl for the land-detector report below.
# Work stealing: a worker that runs out takes tests queued for the other, so one long flow
# near the end does not leave a core idle.
bg python-sitl "${pytest[@]}" -n 2 --dist worksteal --basetemp "$logs/pytest-sitl" tests/python
bg rust-tests nice -n 10 cargo nextest run --workspace --all-targets --profile quick
wait_for python-sitl rust-tests build-boards
# Nothing but the fuzz build may compile beside round 2: with a compile of the Rust tests
# (nice 10) beside them, 3 HIL flows failed three times and the stage took 977 s instead of
# about 400; with .ci/run's clippy (nice 19) still running, 2 failed (both measured).
# $SMH_HIL_AFTER_PIDS: processes (.ci/run's checks) round 2 waits for.
for pid in ${SMH_HIL_AFTER_PIDS:-}; do
    while kill -0 "$pid" 2>/dev/null; do sleep 2; done
done

# On the boards' defaults: the estimator, fed one SMH_HIL_SENSORS (146 B) a tick, which QEMU
# runs at 1.3-1.9x real time (tools/hil-speed.sh), so the flows that time the vehicle with the
# wall clock run too (at --speed 1 on HIL).
# One board at a time: each QEMU keeps a core busy and the flows run at wall clock (both at
# once, measured on the truth: 6 of 19 flows on each board missed their deadlines).
stage python-hil-mps2 env SMH_VEHICLE=hil "${pytest[@]}" \
    tests/python/test_sitl_pymavlink.py tests/python/test_mission_pymavlink.py \
    tests/python/test_mission_mavsdk.py tests/python/test_mission_mavproxy.py \
    "tests/python/test_ftp.py::test_a_vehicle_without_files_answers_with_an_empty_read_only_root"
stage python-hil-f405 env SMH_VEHICLE=hil SMH_BOARD=stm32f405 "${pytest[@]}" \
    tests/python/test_sitl_pymavlink.py tests/python/test_mission_pymavlink.py
wait_for rust-tests build-fuzz

# The long runs are reports: tools/fuzz.sh --runs 10000000, tools/speed_report.py
# --sweep-runs 200 --log-mb 100, tools/hil-speed.sh 20 (docs/robustness.md, docs/speed.md,
# docs/hil.md).
fuzz_stage() {
    (cd firmware/fuzz && cargo test -q)
    bash tools/fuzz.sh --jobs 2 --time "${SMH_FUZZ_SMOKE_S:-15}"
}
# Then the smoke of tools/hil-speed.sh (2 s a run; the report is 20 s, docs/hil.md).
bg rust-hil bash -c "cargo nextest run --workspace --all-targets -E 'binary(hil_qemu)' &&
    bash tools/hil-speed.sh 2"
bg fuzz nice -n 10 bash -c "$(declare -f fuzz_stage); fuzz_stage"
# With the land detector over every flight the SITL suite recorded (docs/failures.md).
bg report-smoke nice -n 10 bash -c "'$py' tools/speed_report.py --no-build --runs 3 --sweep-runs 4 \
    --log-mb 1 && '$py' tools/land_detector_report.py '$logs/pytest-sitl'"
wait_bg

report
if [ ${#failed[@]} -gt 0 ]; then
    echo "FAILED: ${failed[*]}" >&2
    exit 1
fi
echo "all tests passed"
