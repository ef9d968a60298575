#!/bin/sh
# bench.sh - time ./raytracer against the Embree peer on the bench/gen scenes (SPEC §8).
#
#   sh bench/bench.sh [RAYTRACER]          (make bench; RAYTRACER defaults to ./raytracer)
#
# Environment:
#   SCALE=F       primitive-count factor for bench/gen (default 1; 0.1 is quick)
#   RUNS=N        runs per program and scene, medians reported (default 3)
#   THREADS=N     pass -j N to both programs (default: theirs, all CPUs)
#   EMBREE_REF=P  the peer (default /tmp/embree_ref/embree_ref); skipped if absent
#   BASELINE=P    a previous raytracer binary to run too, rows 'previous'
#   BASELINE_REV=R  or a git revision of this repository, built into a
#                 temporary directory, for the same rows
#   SCENES="a b"  run only these scenes (default all)
#
# Scenes are generated into bench/out/ only when missing or made at another
# SCALE. Each run goes through bench/rss (wall time, peak RSS). Per scene and
# run the order is ours, previous, peer, peer --packets (ours and previous
# swapped on even runs), so drifts hit all alike. The
# table goes to stdout and, as Markdown, to bench/last.md. A program that is
# missing or fails shows '-'. Exit status: 0, or 1 if ours failed anywhere.
set -u

RT=${1:-./raytracer}
SCALE=${SCALE:-1}
RUNS=${RUNS:-3}
THREADS=${THREADS:-}
PEER=${EMBREE_REF:-/tmp/embree_ref/embree_ref}
BASE=${BASELINE:-}
BASE_REV=${BASELINE_REV:-}
BENCH=$(dirname "$0")
GEN=$BENCH/gen
RSS=$BENCH/rss
OUT=$BENCH/out
ALL="spheres10k spheres1m icosphere terrain random_tris teapot_stadium glass_room mirrors lights64 multicam"
SCENES=${SCENES:-$ALL}

die() { echo "bench: error: $*" >&2; exit 2; }

case $RUNS in ''|*[!0-9]*|0) die "RUNS: expected a positive integer, found '$RUNS'" ;; esac
JOPT=
if [ -n "$THREADS" ]; then
    case $THREADS in *[!0-9]*|0) die "THREADS: expected a positive integer, found '$THREADS'" ;; esac
    JOPT="-j $THREADS"
fi
NSCALE=$(awk -v s="$SCALE" 'BEGIN { if (s !~ /^[0-9]*\.?[0-9]+([eE][-+]?[0-9]+)?$/ && s !~ /^[0-9]+\.$/ || s + 0 <= 0) exit 1; printf "%.6g", s + 0 }') ||
    die "SCALE: expected a positive number, found '$SCALE'"
for s in $SCENES; do
    case " $ALL " in *" $s "*) ;; *) die "SCENES: unknown scene '$s' (known: $ALL)" ;; esac
done
[ -x "$GEN" ] || die "$GEN is not built (make bench/gen)"
[ -x "$RSS" ] || die "$RSS is not built (make bench/rss)"

HAVE_OURS=1
[ -x "$RT" ] || { HAVE_OURS=0; echo "bench: warning: $RT is not an executable; its columns will be '-'" >&2; }
HAVE_BASE=0
[ -z "$BASE" ] || [ -x "$BASE" ] || die "BASELINE: $BASE is not an executable"
[ -z "$BASE" ] || HAVE_BASE=1
HAVE_PEER=1
[ -x "$PEER" ] || { HAVE_PEER=0; echo "bench: note: no Embree peer at $PEER (set EMBREE_REF); ours only" >&2; }

# ---------------------------------------------------------------- scenes
mkdir -p "$OUT" || exit 1
if [ ! -f "$OUT/SCALE" ] || [ "$(cat "$OUT/SCALE")" != "$NSCALE" ]; then
    rm -f "$OUT/SCALE"
    for s in $ALL; do rm -f "$OUT/$s.txt"; done
fi
missing=
for s in $SCENES; do [ -f "$OUT/$s.txt" ] || missing="$missing $s"; done
if [ -n "$missing" ]; then
    echo "bench: generating$missing at SCALE=$NSCALE into $OUT" >&2
    # shellcheck disable=SC2086
    "$GEN" -s "$NSCALE" "$OUT" $missing >&2 || { echo "bench: error: $GEN failed" >&2; exit 1; }
    echo "$NSCALE" > "$OUT/SCALE" || exit 1
fi

# ---------------------------------------------------------------- runs
TMP=$(mktemp -d "${TMPDIR:-/tmp}/bench.XXXXXX") || exit 1
trap 'rm -rf "$TMP"' EXIT
trap 'exit 130' INT
trap 'exit 143' TERM
RES=$TMP/results
if [ -n "$BASE_REV" ]; then
    [ "$HAVE_BASE" = 0 ] || die "give BASELINE or BASELINE_REV, not both"
    mkdir "$TMP/base" || exit 1
    echo "bench: building revision $BASE_REV as the baseline" >&2
    { git -C "$BENCH/.." archive "$BASE_REV" | tar -x -C "$TMP/base"; } &&
        make -s -C "$TMP/base" raytracer >&2 || die "cannot build revision $BASE_REV"
    BASE=$TMP/base/raytracer
    HAVE_BASE=1
fi
: > "$RES"
OURS_FAILED=0

# run_one KIND CMD... : run CMD under rss, append one result line to $RES:
# scene kind ok prims parse build render wall rays rss_kb status
run_one() {
    kind=$1
    shift
    rm -rf "$TMP/img" && mkdir "$TMP/img" || exit 1
    "$RSS" "$@" > "$TMP/stdout" 2> "$TMP/log"
    awk -v scene="$scene" -v kind="$kind" '
        /^stats: / {
            cam = 0; p = ""; b = ""; r = ""; ry = ""; pr = ""; tr = ""; sp = ""
            for (i = 2; i <= NF; i++) {
                if ($i == "camera") cam = 1
                e = index($i, "=")
                if (e < 2) continue
                k = substr($i, 1, e - 1); v = substr($i, e + 1); sub(/s$/, "", v)
                if (k == "parse") p = v; else if (k == "build") b = v
                else if (k == "render") r = v; else if (k == "rays") ry = v
                else if (k == "primitives") pr = v
                else if (k == "tris") tr = v; else if (k == "spheres") sp = v
            }
            if (cam) {
                ncam++; render += r; rays += ry
                if (ncam == 1) { cp = p; cb = b; if (tr != "" || sp != "") cprims = tr + sp }
            } else if (p != "") {
                nscene++; parse += p; build += b; if (pr != "") prims = pr
            }
            next
        }
        /^wall=[0-9.]+ maxrss_kb=[0-9]+ status=[0-9]+$/ {
            split($0, f, /[ =]/); wall = f[2]; kb = f[4]; st = f[6]; seen = 1
        }
        END {
            if (!seen) st = 127
            if (nscene == 0) { parse = cp; build = cb; prims = cprims }
            if (prims == "") prims = "-"
            ok = (seen && st == 0 && ncam > 0 && parse != "")
            if (ok)
                printf "%s %s 1 %s %.6f %.6f %.6f %.6f %.0f %d %d\n", scene, kind, prims, parse, build, render, wall, rays, kb, st
            else
                printf "%s %s 0 - - - - - - - %d\n", scene, kind, st
        }' "$TMP/log" >> "$RES" || exit 1
    tail -n 1 "$RES" | awk -v runs="$RUNS" -v run="$run" '{
        if ($3 == 1) printf "bench: %-15s %-8s run %d/%d  total %7.3fs  render %7.3fs  %6.1f MB\n", $1, $2, run, runs, $8, $7, $10 / 1024
        else printf "bench: %-15s %-8s run %d/%d  FAILED (status %s)\n", $1, $2, run, runs, $11 }' >&2
    if [ "$(tail -n 1 "$RES" | cut -d" " -f3)" = 0 ]; then
        [ "$kind" = ours ] && OURS_FAILED=1
        grep -v '^wall=' "$TMP/log" | grep -v '^stats: ' | head -n 3 | sed 's/^/bench:     /' >&2
    fi
}

for scene in $SCENES; do
    f=$OUT/$scene.txt
    run=1
    while [ "$run" -le "$RUNS" ]; do
        # ours and previous take turns to go first: the first after the
        # peer finds its memory freshly given back (slower to touch on a
        # virtual machine), the second reuses what the first freed
        if [ $((run % 2)) = 1 ]; then pair="ours prev"; else pair="prev ours"; fi
        for who in $pair; do
            if [ "$who" = prev ]; then
                # shellcheck disable=SC2086
                [ "$HAVE_BASE" = 1 ] && run_one prev "$BASE" --stats $JOPT -o "$TMP/img" "$f"
            elif [ "$HAVE_OURS" = 1 ]; then
                # shellcheck disable=SC2086
                run_one ours "$RT" --stats $JOPT -o "$TMP/img" "$f"
            else
                echo "$scene ours 0 - - - - - - - 127" >> "$RES"
            fi
        done
        if [ "$HAVE_PEER" = 1 ]; then
            # shellcheck disable=SC2086
            run_one peer "$PEER" --stats $JOPT -o "$TMP/img" "$f"
            # shellcheck disable=SC2086
            run_one packets "$PEER" --stats --packets $JOPT -o "$TMP/img" "$f"
        fi
        run=$((run + 1))
    done
done

# ---------------------------------------------------------------- report
REV=$(git -C "$BENCH/.." rev-parse --short HEAD 2>/dev/null) || REV=-
NPROC=$(nproc 2>/dev/null || getconf _NPROCESSORS_ONLN 2>/dev/null || echo -)
CPU=$(awk -F': *' '/^model name/ { print $2; exit }' /proc/cpuinfo 2>/dev/null)
[ -n "$CPU" ] || CPU=-
DATE=$(date '+%Y-%m-%d %H:%M:%S %Z')
ARCH=$(uname -m)

report() {   # report text|md
    awk -v mode="$1" -v peer="$HAVE_PEER" -v base="$HAVE_BASE" '
    function median(key, n,   i, j, t, a) {
        for (i = 1; i <= n; i++) a[i] = val[key, i]
        for (i = 2; i <= n; i++) { t = a[i]; for (j = i - 1; j >= 1 && a[j] > t; j--) a[j + 1] = a[j]; a[j + 1] = t }
        return n % 2 ? a[(n + 1) / 2] : (a[n / 2] + a[n / 2 + 1]) / 2
    }
    function fmt(x, f) { return x == "" ? "-" : sprintf(f, x) }
    function row(c1, c2, c3, c4, c5, c6, c7, c8, c9, c10, c11, c12) {
        if (mode == "md")
            printf "| %s | %s | %s | %s | %s | %s | %s | %s | %s | %s | %s | %s |\n", c1, c2, c3, c4, c5, c6, c7, c8, c9, c10, c11, c12
        else
            printf "%-15s %9s %-8s %7s %7s %8s %8s %8s %8s %7s %7s %6s\n", c1, c2, c3, c4, c5, c6, c7, c8, c9, c10, c11, c12
    }
    {
        s = $1; k = $2
        if (!(s in seen)) { seen[s] = 1; order[++ns] = s }
        if (prims[s] == "" && $4 != "-") prims[s] = $4
        if ($3 != 1) next
        n = ++cnt[s, k]
        val[s SUBSEP k SUBSEP "parse", n] = $5
        val[s SUBSEP k SUBSEP "build", n] = $6
        val[s SUBSEP k SUBSEP "render", n] = $7
        val[s SUBSEP k SUBSEP "wall", n] = $8
        val[s SUBSEP k SUBSEP "mrays", n] = $7 > 0 ? $9 / $7 / 1e6 : 0
        val[s SUBSEP k SUBSEP "rss", n] = $10 / 1024
    }
    END {
        nk = 1; kinds[1] = "ours"
        if (base) kinds[++nk] = "prev"
        if (peer) { kinds[++nk] = "peer"; kinds[++nk] = "packets" }
        names["ours"] = "ours"; names["prev"] = "previous"; names["peer"] = "embree"; names["packets"] = "packets"
        split("parse build render wall mrays rss", metrics, " ")
        if (mode == "md") {
            row("scene", "prims", "impl", "parse s", "build s", "render s", "total s", "Mrays/s", "RSS MB", "total ×", "render ×", "RSS ×")
            print "|---|--:|---|--:|--:|--:|--:|--:|--:|--:|--:|--:|"
        } else {
            row("scene", "prims", "impl", "parse", "build", "render", "total", "Mrays/s", "RSS MB", "total×", "render×", "RSS×")
        }
        for (i = 1; i <= ns; i++) {
            s = order[i]
            for (j = 1; j <= nk; j++) {
                k = kinds[j]; n = cnt[s, k]
                for (m = 1; m <= 6; m++) med[k, metrics[m]] = n > 0 ? median(s SUBSEP k SUBSEP metrics[m], n) : ""
                rt = rr = rm = ""
                if (j > 1 && cnt[s, "ours"] > 0 && n > 0) {
                    if (med[k, "wall"] > 0) { rt = med["ours", "wall"] / med[k, "wall"]; lt[k] += log(rt); nt[k]++ }
                    if (med[k, "render"] > 0) { rr = med["ours", "render"] / med[k, "render"]; lr[k] += log(rr); nr[k]++ }
                    if (med[k, "rss"] > 0) { rm = med["ours", "rss"] / med[k, "rss"]; lm[k] += log(rm); nm[k]++ }
                }
                row(j == 1 ? s : "", j == 1 ? (prims[s] == "" ? "-" : prims[s]) : "", names[k],
                    fmt(med[k, "parse"], "%.3f"), fmt(med[k, "build"], "%.3f"), fmt(med[k, "render"], "%.3f"),
                    fmt(med[k, "wall"], "%.3f"), fmt(med[k, "mrays"], "%.2f"), fmt(med[k, "rss"], "%.1f"),
                    fmt(rt, "%.2f"), fmt(rr, "%.2f"), fmt(rm, "%.2f"))
            }
        }
        if (mode == "md") print ""
        print "ratios are ours / the program of the row (> 1: ours slower or bigger); times in seconds, medians of each column"
        if (mode == "md") print ""
        for (j = 2; j <= nk; j++) {
            k = kinds[j]
            line = sprintf("geometric mean ours/%s: total %s  render %s  RSS %s  (%d scenes)", names[k],
                nt[k] ? sprintf("%.2f", exp(lt[k] / nt[k])) : "-", nr[k] ? sprintf("%.2f", exp(lr[k] / nr[k])) : "-",
                nm[k] ? sprintf("%.2f", exp(lm[k] / nm[k])) : "-", nt[k])
            print (mode == "md" ? "* " : "") line
        }
    }' "$RES"
}

echo
echo "raytracer bench  $DATE  rev $REV  $ARCH  $NPROC CPUs  $CPU"
echo "SCALE=$NSCALE RUNS=$RUNS THREADS=${THREADS:-all} ours=$RT previous=${BASE_REV:-${BASE:--}} peer=$( [ "$HAVE_PEER" = 1 ] && echo "$PEER" || echo - )"
echo
report text
{
    echo "# raytracer benchmark"
    echo
    echo "* date: $DATE"
    echo "* revision: $REV"
    echo "* machine: $ARCH, $NPROC CPUs, $CPU"
    echo "* SCALE=$NSCALE, RUNS=$RUNS, THREADS=${THREADS:-all}; ours: \`$RT\`; peer: \`$( [ "$HAVE_PEER" = 1 ] && echo "$PEER" || echo - )\` (embree: single rays, packets: \`--packets\`); previous: \`${BASE_REV:-${BASE:--}}\`"
    echo
    report md
} > "$BENCH/last.md.tmp" && mv "$BENCH/last.md.tmp" "$BENCH/last.md" || echo "bench: error: cannot write $BENCH/last.md" >&2
echo
echo "bench: table written to $BENCH/last.md" >&2
exit "$OURS_FAILED"
