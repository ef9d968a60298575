#!/bin/sh
# same_bytes.sh - check that two raytracer binaries make the same images
# and the same --stats counts (rays=, primitives=, cells=, refs=,
# subgrids=; the times are dropped) on the given scenes.
#
#   sh bench/same_bytes.sh OLD NEW [SCENE...]    (default: tests/scenes/*.txt)
#
# Environment: THREADS=N passes -j N to both (default 2). Prints one line
# per scene and a summary; exit status 0 when every scene matched, 1 when
# any differed or either binary failed on it, 2 on a usage error.
set -u

[ $# -ge 2 ] || { echo "usage: sh bench/same_bytes.sh OLD NEW [SCENE...]" >&2; exit 2; }
OLD=$1
NEW=$2
shift 2
for b in "$OLD" "$NEW"; do
    [ -x "$b" ] || { echo "same_bytes: error: $b is not an executable" >&2; exit 2; }
done
[ $# -gt 0 ] || set -- tests/scenes/*.txt
THREADS=${THREADS:-2}
TMP=$(mktemp -d "${TMPDIR:-/tmp}/same_bytes.XXXXXX") || exit 2
trap 'rm -rf "$TMP"' EXIT
trap 'exit 130' INT

# --stats lines without their times: parse=, build=, render= and Mrays/s go
stats() {
    sed -n 's/^stats: //p' "$1" |
        sed -e 's/ parse=[0-9.]*s//' -e 's/ build=[0-9.]*s//' -e 's/ render=[0-9.]*s//' \
            -e 's/ [0-9.]* Mrays\/s//'
}

npass=0
nfail=0
for s in "$@"; do
    rm -rf "$TMP/old" "$TMP/new"
    mkdir "$TMP/old" "$TMP/new" || exit 2
    why=
    "$OLD" -q --stats -j "$THREADS" -o "$TMP/old" "$s" 2>"$TMP/old.err"
    ro=$?
    "$NEW" -q --stats -j "$THREADS" -o "$TMP/new" "$s" 2>"$TMP/new.err"
    rn=$?
    [ "$ro" -eq "$rn" ] || why="exit status $ro against $rn"
    if [ -z "$why" ]; then
        stats "$TMP/old.err" | sed "s|$TMP/old|OUT|g" >"$TMP/old.stats"
        stats "$TMP/new.err" | sed "s|$TMP/new|OUT|g" >"$TMP/new.stats"
        cmp -s "$TMP/old.stats" "$TMP/new.stats" || why="--stats differ: $(diff "$TMP/old.stats" "$TMP/new.stats" | grep '^[<>]' | head -2 | tr '\n' ' ')"
    fi
    if [ -z "$why" ]; then
        nimg=0
        for f in "$TMP/old"/*.ppm; do
            [ -e "$f" ] || continue
            n=$TMP/new/$(basename "$f")
            nimg=$((nimg + 1))
            cmp -s "$f" "$n" || { why="$(basename "$f") differs"; break; }
        done
        [ -n "$why" ] || [ "$(ls "$TMP/new" | wc -l)" -eq "$nimg" ] || why="the image sets differ"
    fi
    if [ -z "$why" ]; then
        npass=$((npass + 1))
        echo "same: $s ($nimg images; $(grep -c '' "$TMP/new.stats") stats lines)"
    else
        nfail=$((nfail + 1))
        echo "DIFFERENT: $s: $why"
    fi
done
echo "$npass same, $nfail different"
[ "$nfail" -eq 0 ]
