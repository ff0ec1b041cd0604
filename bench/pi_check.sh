#!/usr/bin/env bash
# make pi-check: the Pi install of hardware/README.md, verbatim, in an emulated Pi Zero.
#
#   sudo make pi-check          (root: debootstrap, chroot, binfmt_misc; about 10 minutes, plus
#                                about 20 the first time, when the userland is built)
#
# 1. A Debian bookworm armel userland from Debian's packages (mmdebstrap --arch=armel
#    --variant=minbase with the packages of the README's apt line: apt resolves and downloads
#    on this machine, dpkg and the maintainer scripts run under qemu; debootstrap --foreign's
#    second stage, which parses the package index with perl under emulation, took over 40
#    minutes here without finishing), kept in $NB_PI_CACHE (default .cache/pi-rootfs,
#    gitignored) and rebuilt only when that package list changes. Why armel: Raspberry Pi
#    OS's armhf is built for ARMv6 + VFP, but Debian's armhf (the only armhf Debian's packages
#    give) is ARMv7 and dies on the ARM1176 with an illegal instruction; armel (ARMv5TE,
#    soft-float ABI) runs on it. What that changes: numpy and Python are soft-float builds
#    (floating point in library calls, slower than Raspberry Pi OS's hard-float build on a real
#    Pi), and the C kernel is built with -mfloat-abi=softfp (VFP inside, the soft-float
#    convention at its edges) instead of Raspberry Pi OS's hard-float default.
# 2. Every ARM process runs under `qemu-arm-static` with QEMU_CPU=arm1176 (uname -m: armv6l;
#    ARMv7 instructions raise SIGILL, checked below), through a binfmt_misc entry
#    (nb-qemu-arm, flag F) registered for the run and removed after it, so that child
#    processes (the watchdog, gcc) are emulated too. sudo in the chroot keeps QEMU_CPU
#    (/etc/sudoers.d/qemu-cpu). Where binfmt_misc cannot be registered the check says so and
#    runs `fly --sim --no-watchdog` through `qemu-arm -L` instead (no child processes).
# 3. A fresh copy of the userland per run (`run/`); the host's CA certificates, pip.conf and
#    resolv.conf are copied in (the emulated Pi sits behind the host's network); the pure wheel
#    from `make wheels`, examples/snn.json as my-evolved-snn.json and bench/onboard.py go to
#    /root/pi, the folder the README's "copy to the Pi" step fills.
# 4. The README's block between `<!-- pi-check: begin` and `<!-- pi-check: end -->` runs there
#    verbatim (bash -e). Then: `fly --sim` for $NB_PI_DURATION s (30) with the watchdog, with
#    --backend c and --backend reference; a SIGSTOP of a real-clock flight must trip the
#    watchdog; bench/onboard.py (costs, equality). The same flights and bench run on this
#    machine; the data rows of all four logs must be identical.
# Results: $NB_PI_OUT (default out/pi-check): report.md, report.json, the logs and outputs.
set -euo pipefail

ROOT=$(cd "$(dirname "$0")/.." && pwd)
CACHE=${NB_PI_CACHE:-$ROOT/.cache/pi-rootfs}
OUT=${NB_PI_OUT:-$ROOT/out/pi-check}
MIRROR=${NB_PI_MIRROR:-http://deb.debian.org/debian}
PY=${PY:-$ROOT/.venv/bin/python}
DURATION=${NB_PI_DURATION:-30}
# bench/onboard.py's sizes, the same on both machines: gcc under emulation takes about a minute
# per network on a busy 2-core machine, so one random network per kind (and the example SNN)
BENCH=${NB_PI_BENCH:---networks 1 --equal-steps 500 --steps 500 --repeats 3 --frames 20}
SUITE=bookworm
BINFMT=nb-qemu-arm
BINFMT_DIR=/proc/sys/fs/binfmt_misc
BASE=$CACHE/base
RUN=$CACHE/run
README=$ROOT/hardware/README.md
REGISTERED=0
T_START=$(date +%s)

log() { echo "pi-check: $*" >&2; }
die() { log "error: $*"; exit 1; }

[ "$(id -u)" = 0 ] || die "needs root (debootstrap, chroot, binfmt_misc): sudo make pi-check"
[ -x "$PY" ] || die "no $PY (make venv first)"

# ------------------------------------------------------------------------------ host tools
if ! command -v mmdebstrap >/dev/null || ! command -v arch-test >/dev/null \
        || [ ! -x /usr/bin/qemu-arm-static ]; then
    log "installing mmdebstrap, arch-test and qemu-user-static (apt)"
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
        mmdebstrap arch-test qemu-user-static >/dev/null
fi

mounted_under() { awk -v p="$1" '$2 == p || index($2, p "/") == 1 {print $2}' /proc/mounts; }

# rm -rf only once nothing is mounted below (a mounted /proc or /dev must never be deleted)
safe_rm() {
    local dir=$1 m
    [ -e "$dir" ] || return 0
    for m in $(mounted_under "$dir" | sort -r); do umount "$m" || umount -l "$m" || true; done
    [ -z "$(mounted_under "$dir")" ] || die "still mounted under $dir; not deleting it"
    rm -rf --one-file-system "$dir"
}

binfmt_register() {
    if ! mountpoint -q "$BINFMT_DIR"; then
        mount -t binfmt_misc binfmt_misc "$BINFMT_DIR" 2>/dev/null || return 1
    fi
    [ -e "$BINFMT_DIR/$BINFMT" ] && return 0
    printf '%s' ":$BINFMT:M::\\x7fELF\\x01\\x01\\x01\\x00\\x00\\x00\\x00\\x00\\x00\\x00\\x00\\x00\\x02\\x00\\x28\\x00:\\xff\\xff\\xff\\xff\\xff\\xff\\xff\\x00\\xff\\xff\\xff\\xff\\xff\\xff\\xff\\xff\\xfe\\xff\\xff\\xff:/usr/bin/qemu-arm-static:F" \
        > "$BINFMT_DIR/register" 2>/dev/null || return 1
    REGISTERED=1
}

cleanup() {
    local m
    for m in $(mounted_under "$RUN" | sort -r); do umount "$m" || umount -l "$m" || true; done
    if [ "$REGISTERED" = 1 ] && [ -e "$BINFMT_DIR/$BINFMT" ]; then
        echo -1 > "$BINFMT_DIR/$BINFMT" || true
    fi
}
trap cleanup EXIT

MODE=binfmt
binfmt_register || MODE=qemu-L
log "ARM processes via $MODE"

# ------------------------------------------------------------------------------ the README block
block() {   # the lines of the pi-check block of hardware/README.md, fences left out
    awk '/<!-- pi-check: begin/ {on=1; next} /<!-- pi-check: end/ {on=0} on' "$README" \
        | grep -v '^```' | grep -v '^[[:space:]]*$'
}
[ -n "$(block)" ] || die "no pi-check block in $README"
# the packages of its `apt install -y` lines, comments left out
PKGS=$(block | sed -n 's/.*apt install -y \([^#]*\).*/\1/p' | tr -s ' \n' ' ' | sed 's/ *$//')
INCLUDE=$(echo "$PKGS sudo ca-certificates" | tr ' ' ',')

in_chroot() {   # a command in the emulated Pi, as root, at /root/pi
    env -i HOME=/root PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin \
        LANG=C.UTF-8 TERM=dumb QEMU_CPU=arm1176 chroot "$1" /bin/bash -c "cd /root/pi 2>/dev/null; $2"
}

# ------------------------------------------------------------------------------ 1. the userland
if [ "$MODE" = binfmt ] && [ "$(cat "$BASE/.nb-packages" 2>/dev/null)" != "$INCLUDE" ]; then
    log "building the armel userland ($INCLUDE) in $BASE (mmdebstrap; 20-40 minutes)"
    mkdir -p "$CACHE"
    safe_rm "$BASE.tmp"
    t0=$(date +%s)
    mmdebstrap --mode=root --arch=armel --variant=minbase --include="$INCLUDE" \
        "$SUITE" "$BASE.tmp" "$MIRROR" > "$CACHE/build.log" 2>&1 \
        || die "mmdebstrap failed (see $CACHE/build.log)"
    [ -z "$(mounted_under "$BASE.tmp")" ] || die "mmdebstrap left mounts under $BASE.tmp"
    echo 'Defaults env_keep += "QEMU_CPU"' > "$BASE.tmp/etc/sudoers.d/qemu-cpu"
    chmod 0440 "$BASE.tmp/etc/sudoers.d/qemu-cpu"
    echo "$INCLUDE" > "$BASE.tmp/.nb-packages"
    safe_rm "$BASE"
    mv "$BASE.tmp" "$BASE"
    log "userland built in $(( $(date +%s) - t0 )) s"
fi

# ------------------------------------------------------------------------------ 2. this run's copy
mkdir -p "$OUT"
rm -f "$OUT"/*.csv "$OUT"/*.json "$OUT"/*.jsonl "$OUT"/*.log "$OUT"/*.out "$OUT"/report.md
WHEEL=$(ls "$ROOT"/dist/neuroblimp-*-py3-none-any.whl 2>/dev/null | tail -1)
[ -n "$WHEEL" ] || WHEEL=$("$PY" "$ROOT/scripts/pure_wheel.py" --out "$ROOT/dist")
log "wheel $(basename "$WHEEL")"
if [ "$MODE" = binfmt ]; then
    [ -d "$BASE" ] || die "no userland in $BASE"
    t0=$(date +%s)
    safe_rm "$RUN"
    cp -a "$BASE" "$RUN"
    mount -t proc proc "$RUN/proc"
    cp /etc/resolv.conf "$RUN/etc/resolv.conf" 2>/dev/null || true
    cp /etc/hosts "$RUN/etc/hosts" 2>/dev/null || true
    cp /etc/hostname "$RUN/etc/hostname" 2>/dev/null || true
    if ls /usr/local/share/ca-certificates/*.crt >/dev/null 2>&1; then
        cp /usr/local/share/ca-certificates/*.crt "$RUN/usr/local/share/ca-certificates/"
    fi
    if [ -f /etc/ssl/certs/ca-certificates.crt ]; then
        cp /etc/ssl/certs/ca-certificates.crt "$RUN/etc/ssl/certs/"
    fi
    if [ -f /etc/pip.conf ]; then cp /etc/pip.conf "$RUN/etc/pip.conf"; fi
    mkdir -p "$RUN/root/pi"
    cp "$WHEEL" "$RUN/root/pi/"
    cp "$ROOT/examples/snn.json" "$RUN/root/pi/my-evolved-snn.json"
    cp "$ROOT/bench/onboard.py" "$RUN/root/pi/onboard.py"
    { echo "set -ex"; block; } > "$RUN/root/pi/install.sh"
    log "fresh copy in $(( $(date +%s) - t0 )) s"
fi

# ------------------------------------------------------------------------------ 3. the checks
# the README's sim config (watchdog.timeout 10 s: the simulator's frames run between heartbeats)
FLY="/opt/neuroblimp/venv/bin/neuroblimp fly --sim --controller /etc/neuroblimp/controller.json"
FLY="$FLY --config /opt/neuroblimp/venv/share/neuroblimp/pi-sim.toml --duration $DURATION"
FLY="$FLY --port -1 --json"
HOST_FLY="$PY -m neuroblimp.cli fly --sim --controller $ROOT/examples/snn.json"
HOST_FLY="$HOST_FLY --config $ROOT/examples/pi-sim.toml --duration $DURATION --port -1 --json"

timed() {   # timed NAME CMD...: run, keep stdout/stderr in $OUT/NAME.{out,log}, record rc and s
    local name=$1 t0 rc; shift
    t0=$(date +%s.%N)
    set +e; "$@" > "$OUT/$name.out" 2> "$OUT/$name.log"; rc=$?; set -e
    s=$(awk -v a="$t0" -v b="$(date +%s.%N)" 'BEGIN {printf "%.1f", b - a}')
    echo "{\"name\": \"$name\", \"rc\": $rc, \"s\": $s}" >> "$OUT/steps.jsonl"
    log "$name: exit $rc, $s s"
}
: > "$OUT/steps.jsonl"

if [ "$MODE" = binfmt ]; then
    timed uname in_chroot "$RUN" "uname -m; sudo uname -m"
    timed armv7_refused in_chroot "$RUN" \
        "printf 'int main(void){__asm__ volatile(\"movw r0, #1\");return 0;}' > v7.c && gcc -march=armv7-a -marm -o v7 v7.c && ./v7; echo rc=\$?"
    timed install in_chroot "$RUN" "bash ./install.sh"
    timed arm_c in_chroot "$RUN" "$FLY --backend c --log /root/pi/arm-c.csv"
    timed arm_reference in_chroot "$RUN" "$FLY --backend reference --log /root/pi/arm-reference.csv"
    # a real-clock flight, stopped (SIGSTOP) once the watchdog runs and 5 ticks are logged:
    # the watchdog must kill it (exit 137); a guard kills it after 120 s if the watchdog did not
    timed arm_sigstop in_chroot "$RUN" "$(cat <<'SH'
log=/root/pi/arm-sigstop.csv
/opt/neuroblimp/venv/bin/neuroblimp fly --sim --controller /etc/neuroblimp/controller.json \
    --config /opt/neuroblimp/venv/share/neuroblimp/pi-sim.toml --duration 600 --port -1 \
    --clock real --log $log & p=$!
for i in $(seq 600); do
    if grep -q 'watchdog pid' $log 2>/dev/null && [ "$(grep -vc '^#' $log)" -gt 6 ]; then break; fi
    kill -0 $p 2>/dev/null || break
    sleep 0.5
done
kill -STOP $p && echo "stopped at $(date +%s.%N)"
timeout 120 tail --pid=$p -f /dev/null || { kill -KILL $p; echo "guard: alive 120 s after STOP"; }
wait $p; echo rc=$?
SH
)"
    timed arm_bench in_chroot "$RUN" \
        "/opt/neuroblimp/venv/bin/python onboard.py --controller my-evolved-snn.json $BENCH --json /root/pi/arm-bench.json"
    cp "$RUN"/root/pi/*.csv "$RUN"/root/pi/*.json "$OUT/" 2>/dev/null || true
else
    # dpkg, apt and sudo start ARM children: without binfmt_misc nothing can be installed.
    # A copy installed by an earlier run (with binfmt) still flies, one process, no watchdog.
    log "binfmt_misc cannot be registered here: the README install cannot run (apt, dpkg and" \
        "the watchdog start ARM child processes)"
    SITE=$(ls -d "$RUN"/opt/neuroblimp/venv/lib/python3*/site-packages 2>/dev/null | head -1)
    if [ -n "$SITE" ]; then
        log "flying the copy installed earlier in $RUN through qemu-arm -L, --no-watchdog"
        for b in c reference; do
            timed "arm_$b" env PYTHONPATH="${SITE#"$RUN"}" qemu-arm -cpu arm1176 -L "$RUN" \
                "$RUN/usr/bin/python3" -m neuroblimp.cli fly --sim \
                --controller "$ROOT/examples/snn.json" --duration "$DURATION" --port -1 --json \
                --no-watchdog --backend "$b" --log "$OUT/arm-$b.csv" --force
        done
    else
        log "no installed copy in $RUN either: only this machine's half runs"
    fi
fi

for b in c reference; do
    timed "x86_$b" $HOST_FLY --backend "$b" --log "$OUT/x86-$b.csv" --force
done
timed x86_bench "$PY" "$ROOT/bench/onboard.py" --controller "$ROOT/examples/snn.json" $BENCH \
    --json "$OUT/x86-bench.json"

# ------------------------------------------------------------------------------ 4. the report
"$PY" "$ROOT/bench/pi_report.py" "$OUT" --mode "$MODE" --wall "$(( $(date +%s) - T_START ))"
