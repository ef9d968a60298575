#!/bin/sh
# tests/run.sh - the test loop: every rule of SPEC.md that output can show.
#
#   sh tests/run.sh [./raytracer]
#
# One line per case ("ok" or "FAIL"), then "N passed, N failed"; exit 1 on
# any failure. Needs a POSIX shell, cmp and the programs `make test` builds
# (tests/ppmdiff and the unit tests of UNITS). SKIP_ULIMIT_V=1 skips
# the cases run under `ulimit -v` (sanitizers cannot start there).

RT=${1:-./raytracer}
case $RT in /*) ;; *) RT=$(pwd)/$RT ;; esac
T=$(cd "$(dirname "$0")" && pwd)
DIFF=$T/ppmdiff
TMP=$(mktemp -d "${TMPDIR:-/tmp}/rt-test.XXXXXX") || exit 1
trap 'rm -rf "$TMP"' EXIT
trap 'exit 1' INT TERM
npass=0
nfail=0

pass() { npass=$((npass + 1)); printf 'ok   %s\n' "$1"; }
fail() { nfail=$((nfail + 1)); printf 'FAIL %s\n' "$1${2:+: $2}"; }
# check NAME CONDITION-COMMAND...: pass when the command succeeds
check() { name=$1; shift; if "$@"; then pass "$name"; else fail "$name"; fi; }
fresh() { rm -rf "$TMP/$1"; mkdir -p "$TMP/$1"; echo "$TMP/$1"; }

# a solid W x H image of one colour, written from the rule, not by the program
solid_ppm() {
    printf 'P6\n%d %d\n255\n' "$1" "$2"
    px="\\$(printf %o "$3")\\$(printf %o "$4")\\$(printf %o "$5")"
    n=$(($1 * $2))
    while [ $n -gt 0 ]; do printf "$px"; n=$((n - 1)); done
}

UNITS="test_scene test_trace test_mem"
for tool in "$DIFF" $(for u in $UNITS; do echo "$T/$u"; done); do
    [ -x "$tool" ] || { echo "FAIL $tool is not built: run 'make test'"; exit 1; }
done

# the scenes whose images the loop compares
SCENES=$(ls "$T"/scenes/*.txt)

# ---------------------------------------------------------------- unit tests
for u in $UNITS; do
    if out=$("$T/$u" 2>&1); then pass "unit $u: $(echo "$out" | tail -n 1)"
    else fail "unit $u" "$(echo "$out" | tail -n 5 | tr '\n' ' ')"; fi
done

# ------------------------------------------------ reference images (§2-§7)
# Each scene against the images of independent renderers: sizes equal and at
# most 0.1% of the pixels more than 2 levels off in a channel.
REF=$(fresh ref)
for s in $SCENES; do
    stem=$(basename "$s" .txt)
    if ! "$RT" -q -o "$REF" "$s" >"$TMP/stdout" 2>"$TMP/stderr"; then
        fail "render $stem" "exit $? $(head -n 3 "$TMP/stderr")"
        continue
    fi
    [ -s "$TMP/stdout" ] && fail "render $stem" "wrote to stdout"
    nexp=0
    for e in "$T"/expected/"$stem"_*.ppm; do
        nexp=$((nexp + 1))
        img=$(basename "$e")
        if [ ! -f "$REF/$img" ]; then fail "image $img" "not written"; continue; fi
        if r=$("$DIFF" "$REF/$img" "$e"); then pass "image $img ($r)"
        else fail "image $img" "$r"; fi
    done
    ngot=$(ls "$REF"/"$stem"_*.ppm 2>/dev/null | wc -l)
    [ "$ngot" -eq "$nexp" ] || fail "images of $stem" "$ngot written, $nexp expected"
done

# ---------------------------------------- same bytes: threads, brute force
# §2: the output is a pure function of the scene; the grid answers exactly
# what testing every primitive answers.
for s in $SCENES; do
    stem=$(basename "$s" .txt)
    ok=1
    for j in 1 2 7 8 64; do
        D=$(fresh j$j)
        "$RT" -q -j$j -o "$D" "$s" || ok=0
        for f in "$REF"/"$stem"_*.ppm; do cmp -s "$f" "$D/$(basename "$f")" || ok=0; done
    done
    check "threads -j1 -j2 -j7 -j8 -j64 same bytes: $stem" [ $ok = 1 ]
    D=$(fresh brute)
    ok=1
    "$RT" -q --brute-force -o "$D" "$s" || ok=0
    for f in "$REF"/"$stem"_*.ppm; do cmp -s "$f" "$D/$(basename "$f")" || ok=0; done
    check "grid = brute force, same bytes: $stem" [ $ok = 1 ]
done

# ------------------------------------------------------- bad input (§4)
# Driven by the rows of invalid/EXPECTED.tsv: exit status, the line the first
# message names, no image at all for an error, the images for a warning.
tab=$(printf '\t')
tail -n +2 "$T/invalid/EXPECTED.tsv" | while IFS=$tab read -r file ex line sub desc; do
    path=$T/invalid/$file
    D=$(fresh inv)
    if [ "$file" = does_not_exist.txt ] && [ -e "$path" ]; then
        printf 'FAIL invalid %s: the file exists\n' "$file"; continue
    fi
    "$RT" -o "$D" "$path" >"$TMP/stdout" 2>"$TMP/stderr"
    rc=$?
    first=$(head -n 1 "$TMP/stderr")
    if [ "$ex" = 0 ]; then kind=warning; else kind=error; fi
    if [ "$line" = - ]; then want="$path: $kind: "; else want="$path:$line: $kind: "; fi
    nimg=$(ls "$D" | wc -l)
    why=
    [ $rc -eq "$ex" ] || why="exit $rc, expected $ex"
    case $first in "$want"*) ;; *) why="$why first message '$first', expected '$want...'" ;; esac
    if [ "$sub" != - ] && ! printf '%s' "$first" | grep -qiF -- "$sub"; then
        why="$why message lacks '$sub'"
    fi
    if [ "$ex" = 1 ] && [ "$nimg" -ne 0 ]; then why="$why wrote $nimg files"; fi
    if [ "$ex" = 0 ] && [ "$file" != warn_no_camera.txt ] && [ "$nimg" -eq 0 ]; then
        why="$why wrote no image"
    fi
    [ -s "$TMP/stdout" ] && why="$why wrote to stdout"
    if [ -z "$why" ]; then printf 'ok   invalid %s: %s\n' "$file" "$first"
    else printf 'FAIL invalid %s: %s\n' "$file" "$why"; fi
done >"$TMP/invalid.log"
cat "$TMP/invalid.log"
npass=$((npass + $(grep -c '^ok' "$TMP/invalid.log")))
nfail=$((nfail + $(grep -c '^FAIL' "$TMP/invalid.log")))

# §4 caps: 20 errors then "too many errors"; 20 warnings then a count; -q
D=$(fresh inv)
"$RT" -o "$D" "$T/invalid/too_many_errors.txt" 2>"$TMP/stderr"
check "error cap: 20 errors, then 'too many errors'" \
    [ "$(grep -c ':[0-9]*: error: ' "$TMP/stderr")" -eq 20 -a \
      "$(tail -n 1 "$TMP/stderr")" = "$T/invalid/too_many_errors.txt: error: too many errors" ]
"$RT" -o "$D" "$T/invalid/warn_many.txt" 2>"$TMP/stderr"
check "warning cap: 20 warnings, then '5 more warnings'" \
    [ "$(grep -c ': warning: T' "$TMP/stderr")" -eq 20 -a \
      "$(tail -n 1 "$TMP/stderr")" = "$T/invalid/warn_many.txt: warning: 5 more warnings" ]
"$RT" -q -o "$D" "$T/invalid/warn_many.txt" 2>"$TMP/stderr"
check "-q silences warnings" [ ! -s "$TMP/stderr" ]
"$RT" -q -o "$D" "$T/invalid/span_line_order.txt" 2>"$TMP/stderr"
check "checks spanning entries: all of them, in line order" \
    [ "$(cut -d: -f2 "$TMP/stderr" | tr '\n' ' ')" = "6 7 " ]
"$RT" -o "$D" "$T/invalid/bad_line_hides_checks.txt" 2>"$TMP/stderr"
check "checks spanning entries need every line parsed" [ "$(wc -l <"$TMP/stderr")" -eq 1 ]
"$RT" -o "$D" "$T/invalid" 2>"$TMP/stderr"
rc=$?
check "a directory as scene: exit 1, PATH: error:" \
    [ $rc -eq 1 -a "$(cut -d' ' -f1-2 "$TMP/stderr")" = "$T/invalid: error:" ]

# ------------------------------------------------------------ the CLI (§1)
S1=$T/scenes/p01_single_sphere.txt
S2=$T/scenes/p25_no_final_newline.txt
"$RT" --help >"$TMP/stdout" 2>"$TMP/stderr"
rc=$?
check "--help: usage on stdout, exit 0" [ $rc -eq 0 -a ! -s "$TMP/stderr" -a -s "$TMP/stdout" ]
check "--help names every option" sh -c "for o in -j --threads -o --output-dir -q --quiet --stats -h --help --version; do grep -q -e \"\$o\" '$TMP/stdout' || exit 1; done"
"$RT" -h >"$TMP/stdout2"
check "-h = --help" cmp -s "$TMP/stdout" "$TMP/stdout2"
"$RT" --version >"$TMP/stdout" 2>"$TMP/stderr"
rc=$?
check "--version: on stdout, exit 0" [ $rc -eq 0 -a "$(grep -c '^raytracer [0-9]' "$TMP/stdout")" -eq 1 ]
for bad in "--bogus" "-x" "-j 0" "-j 1025" "-j abc" "-j" "--threads=" "-j 2x" "-o"; do
    # shellcheck disable=SC2086
    "$RT" $bad "$S1" >"$TMP/stdout" 2>"$TMP/stderr"
    rc=$?
    check "usage error '$bad': exit 2, message, nothing written" \
        [ $rc -eq 2 -a -s "$TMP/stderr" -a ! -s "$TMP/stdout" ]
done
"$RT" >/dev/null 2>&1
rc=$?
check "no scene given: exit 2" [ $rc -eq 2 ]
"$RT" -q >/dev/null 2>&1
rc=$?
check "options but no scene: exit 2" [ $rc -eq 2 ]
for form in "-j 3" "-j3" "--threads 3" "--threads=3"; do
    D=$(fresh form)
    # shellcheck disable=SC2086
    "$RT" $form -o "$D" "$S1"
    check "thread option form '$form'" cmp -s "$D/p01_single_sphere_0.ppm" "$REF/p01_single_sphere_0.ppm"
done
D=$(fresh form)
"$RT" --output-dir="$D" "$S1" && "$RT" -o"$D/" "$S2"
check "--output-dir=DIR and -oDIR/" [ -f "$D/p01_single_sphere_0.ppm" -a -f "$D/p25_no_final_newline_0.ppm" ]

# several scenes, one bad: the good ones still written, exit 1
D=$(fresh multi)
"$RT" -o "$D" "$S1" "$T/invalid/radius_zero.txt" "$S2" >"$TMP/stdout" 2>"$TMP/stderr"
rc=$?
check "several scenes, one bad: exit 1, the others written" \
    [ $rc -eq 1 -a -f "$D/p01_single_sphere_0.ppm" -a -f "$D/p25_no_final_newline_0.ppm" \
      -a "$(ls "$D" | wc -l)" -eq 2 ]
check "nothing on stdout while rendering" [ ! -s "$TMP/stdout" ]
"$RT" -o "$D" "$S1" "$T/invalid/does_not_exist.txt" >/dev/null 2>&1
rc=$?
check "a missing scene among good ones: exit 1" [ $rc -eq 1 ]
"$RT" -o "$D" -- "$S1" >/dev/null 2>&1
rc=$?
check "-- ends the options" [ $rc -eq 0 ]

# --stats: its two line formats, printed even with -q; progress only on a tty
"$RT" -q --stats -o "$D" "$S1" 2>"$TMP/stderr"
check "--stats scene line" grep -Eq "^stats: $S1: parse=[0-9]+\.[0-9]{3}s build=[0-9]+\.[0-9]{3}s primitives=1( [a-z]+=[0-9]+)*$" "$TMP/stderr"
check "--stats camera line" grep -Eq "^stats: $S1 camera 0: 128x128 rays=[0-9]+ render=[0-9]+\.[0-9]{3}s [0-9]+\.[0-9]{2} Mrays/s" "$TMP/stderr"
"$RT" -o "$D" "$S1" 2>"$TMP/stderr"
check "no progress when stderr is not a terminal" [ ! -s "$TMP/stderr" ]
if command -v script >/dev/null 2>&1; then        # util-linux: a terminal to write to
    script -qec "'$RT' -o '$D' '$S1'" /dev/null >"$TMP/tty" 2>&1
    check "progress on a terminal: one self-overwriting line, cleared at the end" \
        [ "$(grep -c "camera 0: .*%" "$TMP/tty")" -eq 1 -a "$(tail -c 4 "$TMP/tty" | od -An -c | tr -d ' ')" = '\r033[K' ]
    script -qec "'$RT' -q -o '$D' '$S1'" /dev/null >"$TMP/tty" 2>&1
    check "-q: no progress on a terminal either" [ ! -s "$TMP/tty" ]
fi

# ------------------------------------------------------- output files (§2)
D=$(fresh names)
mkdir -p "$D/a.v2"
cp "$S1" "$D/a.v2/room"
cp "$S1" "$D/.scene"
cp "$S1" "$D/two.dots.txt"
(cd "$D" && "$RT" a.v2/room .scene two.dots.txt)
check "names beside the scene: a.v2/room -> a.v2/room_0.ppm" [ -f "$D/a.v2/room_0.ppm" ]
check "names: .scene -> .scene_0.ppm" [ -f "$D/.scene_0.ppm" ]
check "names: two.dots.txt -> two.dots_0.ppm" [ -f "$D/two.dots_0.ppm" ]
O=$(fresh names-o)
"$RT" -o "$O" "$D/a.v2/room"
check "names with -o: DIR/<basename of stem>_<index>.ppm" [ -f "$O/room_0.ppm" ]
check "camera indices 007, -1, +3 -> _7, _-1, _3" \
    [ -f "$REF/s06_camera_names_7.ppm" -a -f "$REF/s06_camera_names_-1.ppm" -a -f "$REF/s06_camera_names_3.ppm" ]
check "P6 header exactly P6 LF 128 128 LF 255 LF, then 128*128*3 bytes" \
    [ "$(head -c 15 "$REF/p01_single_sphere_0.ppm" | od -An -c | tr -d ' \n')" = 'P6\n128128\n255\n' \
      -a "$(wc -c <"$REF/p01_single_sphere_0.ppm")" -eq $((15 + 128 * 128 * 3)) ]
check "no temporary files left beside the images" [ "$(ls -A "$O")" = room_0.ppm ]
O=$(fresh umask)
(umask 027 && "$RT" -o "$O" "$S1")
check "image mode 0666 & ~umask (umask 027 -> rw-r-----)" \
    [ "$(ls -l "$O/p01_single_sphere_0.ppm" | cut -c1-10)" = "-rw-r-----" ]
(umask 000 && "$RT" -o "$O" "$S2")
check "image mode 0666 & ~umask (umask 000 -> rw-rw-rw-)" \
    [ "$(ls -l "$O/p25_no_final_newline_0.ppm" | cut -c1-10)" = "-rw-rw-rw-" ]
"$RT" -o "$TMP/no/such/dir" "$S1" 2>"$TMP/stderr"
rc=$?
check "missing output directory: exit 1, message names the path" \
    [ $rc -eq 1 -a "$(grep -c "$TMP/no/such/dir" "$TMP/stderr")" -eq 1 ]
: >"$TMP/plainfile"
"$RT" -o "$TMP/plainfile" "$S1" 2>/dev/null
rc=$?
check "output 'directory' is a file: exit 1" [ $rc -eq 1 ]
O=$(fresh fsize)
(ulimit -f 20 && "$RT" -o "$O" "$S1" 2>"$TMP/stderr")
rc=$?
check "file size limit (ulimit -f): exit 1, no file left" [ $rc -eq 1 -a -z "$(ls -A "$O")" ]
check "file size limit: the error names the image" grep -q "p01_single_sphere_0.ppm" "$TMP/stderr"
O=$(fresh replace)
printf 'old' >"$O/p01_single_sphere_0.ppm"
"$RT" -o "$O" "$S1" && cmp -s "$O/p01_single_sphere_0.ppm" "$REF/p01_single_sphere_0.ppm"
check "an existing image is replaced" [ $? -eq 0 ]

# §2 rounding and clamping, from the rule: a scene of background only
R=$(fresh round)
cat >"$R/bg.txt" <<'EOF'
G 5 3 0 (100.5 -7 254.5) (0 0 0)
C 0 (0 0 0) (0 0 -1) (0 1 0) -1 1 -1 1 1 0 10
EOF
cat >"$R/bg2.txt" <<'EOF'
G 2 7 0 (0.49999 300 0.5) (0 0 0)
C 0 (0 0 0) (0 0 -1) (0 1 0) -1 1 -1 1 1 0 10
EOF
"$RT" -o "$R" "$R/bg.txt" "$R/bg2.txt"
solid_ppm 5 3 101 0 255 >"$R/want1.ppm"
solid_ppm 2 7 0 255 1 >"$R/want2.ppm"
check "clamp to [0,255], round half up: (100.5 -7 254.5) -> (101 0 255)" cmp -s "$R/bg_0.ppm" "$R/want1.ppm"
check "clamp and round: (0.49999 300 0.5) -> (0 255 1)" cmp -s "$R/bg2_0.ppm" "$R/want2.ppm"

# §6 ties: of surfaces at exactly the same t, the one written first wins
# (ambient only, a triangle or sphere filling the view: solid images)
R=$(fresh ties)
for order in rg gr; do
    if [ $order = rg ]; then a=0; b=1; want="255 0 0"; else a=1; b=0; want="0 255 0"; fi
    cat >"$R/tri_$order.txt" <<EOF
G 4 4 0 (0 0 255) (255 255 255)
C 0 (0 0 0) (0 0 -1) (0 1 0) -0.5 0.5 -0.5 0.5 1 0 100
M 0 (1 0 0) (0 0 0) (0 0 0) 1 (0 0 0) 1 (1 1 1)
M 1 (0 1 0) (0 0 0) (0 0 0) 1 (0 0 0) 1 (1 1 1)
T (-50 -50 -5) (50 -50 -5) (0 60 -5) $a
T (-50 -50 -5) (50 -50 -5) (0 60 -5) $b
EOF
    cat >"$R/sph_$order.txt" <<EOF
G 4 4 0 (0 0 255) (255 255 255)
C 0 (0 0 0) (0 0 -1) (0 1 0) -0.5 0.5 -0.5 0.5 1 0 100
M 0 (1 0 0) (0 0 0) (0 0 0) 1 (0 0 0) 1 (1 1 1)
M 1 (0 1 0) (0 0 0) (0 0 0) 1 (0 0 0) 1 (1 1 1)
S (0 0 -3) 10 $a
S (0 0 -3) 10 $b
EOF
    # shellcheck disable=SC2086
    solid_ppm 4 4 $want >"$R/want.ppm"
    for kind in tri sph; do
        for flag in "" --brute-force; do
            "$RT" $flag -o "$R" "$R/${kind}_$order.txt"
            check "tie ($kind, order $order${flag:+, $flag}): the first written wins" \
                cmp -s "$R/${kind}_${order}_0.ppm" "$R/want.ppm"
        done
    done
done

# §1 rays= counts the accelerator queries, from the rule: W*H primary rays,
# one shadow ray per light that faces the hit, one per reflection
R=$(fresh rays)
cat >"$R/floor.txt" <<'EOF'
G 16 8 3 (0 0 0) (10 10 10)
C 0 (0 5 0) (0 -1 0) (0 0 -1) -0.5 0.5 -0.25 0.25 1 0 100
M 0 (0.5 0.5 0.5) (0.5 0.5 0.5) (0 0 0) 1 (0 0 0) 1 (1 1 1)
T (-100 0 -100) (-100 0 100) (100 0 100) 0
T (-100 0 -100) (100 0 100) (100 0 -100) 0
EOF
{ cat "$R/floor.txt"; echo "L (0 3 0) (1000 1000 1000)"; echo "L (1 2 -1) (1000 1000 1000)"; } >"$R/lit.txt"
{ cat "$R/floor.txt"; echo "L (0 -3 0) (1000 1000 1000)"; } >"$R/below.txt"
sed 's/(0 0 0) 1 (1 1 1)$/(0.5 0.5 0.5) 1 (1 1 1)/' "$R/floor.txt" >"$R/mirror.txt"
sed 's/ 0 100$/ 6 100/' "$R/floor.txt" >"$R/clipped.txt"
stat_rays() { "$RT" -q --stats -o "$R" "$R/$1" 2>&1 | sed -n 's/.* rays=\([0-9]*\) .*/\1/p'; }
check "rays= no lights, depth 3, opaque: W*H = 128" [ "$(stat_rays floor.txt)" = 128 ]
check "rays= two lights above: 3*W*H = 384" [ "$(stat_rays lit.txt)" = 384 ]
check "rays= a light below the floor issues none: 128" [ "$(stat_rays below.txt)" = 128 ]
check "rays= mirror floor, reflections miss: 2*W*H = 256" [ "$(stat_rays mirror.txt)" = 256 ]
check "rays= floor clipped away by nearClip: 128" [ "$(stat_rays clipped.txt)" = 128 ]
check "rays= nesting cap: 16 * 20001 (s07)" \
    [ "$("$RT" -q --stats -o "$R" "$T/scenes/s07_nesting_cap.txt" 2>&1 | sed -n 's/.* rays=\([0-9]*\) .*/\1/p')" = 320016 ]
check "primitives= counts kept S and T (zero-area dropped)" \
    [ "$("$RT" -q --stats -o "$R" "$T/invalid/warn_zero_area.txt" 2>&1 | sed -n 's/.*primitives=\([0-9]*\).*/\1/p')" = 2 ]

# --------------------------------------------- bounded grid (§8, issue 23)
# Whatever the arrangement, the grid's references stay linear in the
# primitives (coincident and overlapping primitives stay together in one
# cell), no valid scene is refused for memory, and the bytes are brute
# force's. The bounds asserted are SPEC's (about a hundred bytes per
# primitive: at most 16 references each, plus 65536); coincident
# spheres, which no cut separates, stay in one cell: refs= is N.
R=$(fresh bounded)
hdr() {
    echo "G $1 $1 0 (10 10 10) (30 30 30)"
    echo "C 0 ${2:-(0 0 10)} (0 0 -1) (0 1 0) -0.5 0.5 -0.5 0.5 1 0 1e9"
    echo "M 0 (50 50 50) (200 180 160) (100 100 100) 20 (0 0 0) 1 (1 1 1)"
    echo "L ${3:-(5 5 10)} (1000 1000 1000)"
}
{ hdr 16; awk 'BEGIN { for (i = 0; i < 300; i++) print "S (0 0 0) 1 0" }'; } >"$R/coinc_sph.txt"
{ hdr 16; awk 'BEGIN { for (i = 0; i < 300; i++) print "T (-1 -1 0) (1 -1 0) (0 1 0) 0" }'; } >"$R/coinc_tri.txt"
{ hdr 16; awk 'BEGIN { srand(1); for (i = 0; i < 1000; i++) {
    printf "T"; for (v = 0; v < 3; v++) printf " (%.4f %.4f %.4f)", 10*rand()-5, 10*rand()-5, 10*rand()-5
    print " 0" } }'; } >"$R/overlap_tri.txt"
{ hdr 16 "(0 0 1e-299)" "(0 0 1e-299)"; echo "S (0 0 0) 1e-300 0"; } >"$R/tiny_sph.txt"
sed 's/-0.5 0.5 -0.5 0.5 1 0 1e9/-5e-301 5e-301 -5e-301 5e-301 1e-300 0 1e9/' "$R/tiny_sph.txt" >"$R/tiny_sph_near.txt"
{ hdr 8 "(0 0 1e7)" "(0 3e6 5e6)"; awk 'BEGIN { srand(2); for (i = 0; i < 2000; i++)
    printf "S (%.1f %.1f %.1f) 1e6 0\n", 2000*rand()-1000, 2000*rand()-1000, 2000*rand()-1000 }'; } >"$R/big_sph.txt"
# stat NAME FIELD: FIELD= of the scene line of --stats for scene NAME
stat() { "$RT" -q --stats -o "$R" "$R/$1" 2>&1 | sed -n "s/^stats: .*: parse=.* $2=\([0-9]*\).*/\1/p"; }
same_as_brute() {
    D=$(fresh bounded-brute)
    "$RT" -q -o "$R" "$R/$1.txt" && "$RT" -q --brute-force -o "$D" "$R/$1.txt" &&
        cmp -s "$R/$1_0.ppm" "$D/$1_0.ppm"
}
check "300 coincident spheres: refs= 300, cells= at most 8" \
    [ "$(stat coinc_sph.txt refs)" = 300 -a "$(stat coinc_sph.txt cells)" -le 8 ]
check "300 coincident spheres: grid = brute force" same_as_brute coinc_sph
# (a flat grid over the triangle's face still saves the rays that cross its
# box beside the triangle some tests: they may be cut, within the budget)
n=$(stat coinc_tri.txt refs)
check "300 coincident triangles: refs= at most 16 N + 65536 ($n), cells= at most 2 N" \
    [ "${n:-99999999}" -le 70336 -a "$(stat coinc_tri.txt cells)" -le 600 ]
check "300 coincident triangles: grid = brute force" same_as_brute coinc_tri
n=$(stat overlap_tri.txt refs)
check "1000 overlapping triangles: refs= at most 16 N + 65536 ($n)" [ "${n:-99999999}" -le 81536 ]
check "1000 overlapping triangles: grid = brute force" same_as_brute overlap_tri
check "a sphere of radius 1e-300 renders: grid = brute force" same_as_brute tiny_sph
check "a sphere of radius 1e-300 seen from 1e-299: grid = brute force" same_as_brute tiny_sph_near
# the sphere fills the middle of that view: its centre pixel is not the corner's
check "a sphere of radius 1e-300 seen from 1e-299: visible" sh -c \
    "[ \"\$(od -An -tu1 -j\$((13 + 3 * (8 * 16 + 8))) -N3 '$R/tiny_sph_near_0.ppm')\" != \"\$(od -An -tu1 -j13 -N3 '$R/tiny_sph_near_0.ppm')\" ]"
n=$(stat big_sph.txt refs)
check "2000 spheres of radius 1e6 within 1e3: refs= at most 16 N + 65536 ($n)" [ "${n:-99999999}" -le 97536 ]
check "2000 spheres of radius 1e6 within 1e3: grid = brute force" same_as_brute big_sph
# more primitives than one part of the build takes (16384): the budget's
# answer is the parts' total, the same for any number of threads
{ hdr 8; awk 'BEGIN { for (i = 0; i < 20000; i++) print "S (0 0 0) 1 0" }'; } >"$R/coinc_sph_20k.txt"
check "20000 coincident spheres, -j1 and -j5: refs= 20000, cells= 1" \
    [ "$("$RT" -q --stats -j1 -o "$R" "$R/coinc_sph_20k.txt" 2>&1 | sed -n 's/.* cells=\([0-9]*\) refs=\([0-9]*\) .*/\1 \2/p')" = "1 20000" -a \
      "$("$RT" -q --stats -j5 -o "$R" "$R/coinc_sph_20k.txt" 2>&1 | sed -n 's/.* cells=\([0-9]*\) refs=\([0-9]*\) .*/\1 \2/p')" = "1 20000" ]

# ------------------------------------------------- faults and limits (§2, §4)
# Whatever goes wrong: a clear message, exit 1, no partial or temporary file,
# and the other scenes of the same call still rendered.
F=$(fresh faults)
GOOD=$T/scenes/p25_no_final_newline.txt
# run_fault NAME EXPECTED-EXIT SCENE...: into a fresh directory, with GOOD last
run_fault() {
    name=$1 want=$2
    shift 2
    O=$(fresh fault-out)
    "$RT" -o "$O" "$@" "$GOOD" >"$TMP/stdout" 2>"$TMP/stderr"
    rc=$?
    check "$name: exit $want, a message, the good scene still written, nothing else" \
        [ $rc -eq "$want" -a -s "$TMP/stderr" -a ! -s "$TMP/stdout" \
          -a "$(ls -A "$O")" = p25_no_final_newline_0.ppm ]
}
run_fault "scene path is a directory" 1 "$T/scenes"
run_fault "scene path does not exist" 1 "$TMP/no-such-scene.txt"
if [ "$(id -u)" = 0 ]; then
    run_fault "scene file unreadable (/proc/self/mem: EIO)" 1 /proc/self/mem
else
    cp "$S1" "$F/unreadable.txt" && chmod 000 "$F/unreadable.txt"
    run_fault "scene file unreadable (mode 000)" 1 "$F/unreadable.txt"
fi
run_fault "scene file truncated in a vector" 1 "$T/invalid/truncated_last_line.txt"
{ head -n 5 "$S1"; printf 'S (0 0 -5) 1 0'; awk 'BEGIN { for (i = 0; i < 100000; i++) printf " 1.0000"; print "" }'; } >"$F/long_line.txt"
run_fault "a 1 MB line: an error on its line" 1 "$F/long_line.txt"
check "a 1 MB line: the message names line 6" grep -q "long_line.txt:6: error: S: unexpected extra field" "$TMP/stderr"
{ cat "$S1"; printf '#'; awk 'BEGIN { for (i = 0; i < 100000; i++) printf "0123456789"; print "" }'; } >"$F/long_comment.txt"
O=$(fresh fault-out)
"$RT" -o "$O" "$F/long_comment.txt"
check "a 1 MB comment line is read like any other" cmp -s "$O/long_comment_0.ppm" "$REF/p01_single_sphere_0.ppm"
# A file is read in pieces of 256 KB: a file of a few pieces, with an
# undefined material on its last line (found by reading the file again), and
# the same after a byte-order mark; the line counted here by awk.
{ cat "$S1"; awk 'BEGIN { for (i = 0; i < 40000; i++) printf "S (%d 0 -50) 0.5 0\n", i }'
  echo 'S (0 0 -5) 1 9'; } >"$F/pieces.txt"
n=$(awk 'END { print NR }' "$F/pieces.txt")
{ printf '\357\273\277S (0 0 -5) 1 8\n'; cat "$F/pieces.txt"; } >"$F/pieces_bom.txt"
O=$(fresh fault-out)
"$RT" -j1 -o "$O" "$F/pieces.txt" 2>"$TMP/stderr"
rc=$?
check "pieces.txt ($(wc -c <"$F/pieces.txt") bytes): exit 1, the undefined material on its last line ($n)" \
    [ $rc -eq 1 -a -z "$(ls -A "$O")" -a \
      "$(cat "$TMP/stderr")" = "$F/pieces.txt:$n: error: S: material 9 is not defined (no M entry)" ]
"$RT" -j1 -o "$O" "$F/pieces_bom.txt" 2>"$TMP/stderr"
rc=$?
check "the same after a byte-order mark and an S line: both undefined materials, lines 1 and $((n + 1))" \
    [ $rc -eq 1 -a -z "$(ls -A "$O")" -a "$(cat "$TMP/stderr")" = "$(printf '%s\n%s' \
      "$F/pieces_bom.txt:1: error: S: material 8 is not defined (no M entry)" \
      "$F/pieces_bom.txt:$((n + 1)): error: S: material 9 is not defined (no M entry)")" ]
# a 100 MB file of zero bytes, one line: its NUL is found in the first
# piece, and the buffer does not grow to hold the line (ulimit -v 100 MB)
if [ -z "${SKIP_ULIMIT_V:-}" ]; then
    : >"$F/zeros.bin" && truncate -s 100M "$F/zeros.bin" 2>/dev/null ||
        dd if=/dev/zero of="$F/zeros.bin" bs=1M count=100 2>/dev/null
    O=$(fresh fault-out)
    (ulimit -v 100000 && "$RT" -j1 -o "$O" "$F/zeros.bin" 2>"$TMP/stderr")
    rc=$?
    check "100 MB of NUL bytes in one line, in bounded memory: exit 1, the NUL on line 1" \
        [ $rc -eq 1 -a "$(cat "$TMP/stderr")" = "$F/zeros.bin:1: error: NUL byte in the file (not a text scene?)" ]
    rm -f "$F/zeros.bin"
fi
# a scene from a pipe (read whole, not in pieces)
O=$(fresh fault-out)
cat "$S1" | "$RT" -o "$O" /dev/stdin
check "a scene from a pipe is read like its file" cmp -s "$O/stdin_0.ppm" "$REF/p01_single_sphere_0.ppm"
yes 'this is not a scene line' | head -n 10000000 >"$F/garbage.txt"
run_fault "10 million lines of garbage" 1 "$F/garbage.txt"
check "10 million lines of garbage: 20 errors, then too many errors" \
    [ "$(grep -c ': error: unknown entry type' "$TMP/stderr")" -eq 20 ]
O=$(fresh fault-out)
chmod 555 "$O"
if [ "$(id -u)" = 0 ]; then ro=/proc; else ro=$O; fi
"$RT" -o "$ro" "$S1" 2>"$TMP/stderr"
rc=$?
check "output directory not writable ($ro): exit 1, the path named" \
    [ $rc -eq 1 -a "$(grep -c "$ro" "$TMP/stderr")" -ge 1 ]
chmod 755 "$O"

# limits: no recursion depth or scene size brings the program down
{ sed 's/^G 96 96 0 /G 96 96 1000000000 /' "$GOOD"; } >"$F/deep_dull.txt"
r1=$("$RT" -q --stats -o "$F" "$GOOD" 2>&1 | sed -n 's/.* rays=\([0-9]*\) .*/\1/p')
r2=$("$RT" -q --stats -o "$F" "$F/deep_dull.txt" 2>&1 | sed -n 's/.* rays=\([0-9]*\) .*/\1/p')
check "maxRayDepth 10^9 without mirrors traces what depth 0 does ($r1 rays)" [ -n "$r1" -a "$r1" = "$r2" ]
cmp -s "$F/deep_dull_0.ppm" "$REF/p25_no_final_newline_0.ppm"
check "maxRayDepth 10^9 without mirrors: the same image" [ $? -eq 0 ]
awk 'BEGIN { print "G 4 4 0 (0 0 0) (100 100 100)"; print "C 0 (0 0 0) (0 0 -1) (0 1 0) -1 1 -1 1 1 0 100"
             for (i = 0; i < 1000000; i++) printf "M %d (0.%06d 0.5 0.5) (0 0 0) (0 0 0) 1 (0 0 0) 1 (1 1 1)\n", i, i
             print "S (0 0 -5) 100 999999" }' >"$F/materials.txt"
"$RT" -o "$F" "$F/materials.txt" 2>"$TMP/stderr"
rc=$?
solid_ppm 4 4 100 50 50 >"$F/want.ppm"
cmp -s "$F/materials_0.ppm" "$F/want.ppm"
same=$?
check "a million materials: the last one used" [ $rc -eq 0 -a $same -eq 0 ]
awk 'BEGIN { print "G 1 1 0 (7 7 7) (0 0 0)"
             for (i = 0; i < 20000; i++) printf "C %d (0 0 0) (0 0 -1) (0 1 0) -1 1 -1 1 1 0 100\n", i }' >"$F/cameras.txt"
O=$(fresh cams)
"$RT" -o "$O" "$F/cameras.txt"
rc=$?
check "20000 cameras: 20000 images" [ $rc -eq 0 -a "$(ls "$O" | wc -l)" -eq 20000 ]
rm -rf "$O"
if [ -z "$SKIP_ULIMIT_V" ]; then
    O=$(fresh fault-out)
    printf 'G 16384 16384 0 (0 0 0) (0 0 0)\nC 0 (0 0 0) (0 0 -1) (0 1 0) -1 1 -1 1 1 0 10\n' >"$F/big_image.txt"
    (ulimit -v 300000 && "$RT" -o "$O" "$F/big_image.txt" "$GOOD" >"$TMP/stdout" 2>"$TMP/stderr")
    rc=$?
    check "image allocation fails (ulimit -v): exit 1, 'memory', the good scene written" \
        [ $rc -eq 1 -a "$(grep -c memory "$TMP/stderr")" -ge 1 -a "$(ls "$O")" = p25_no_final_newline_0.ppm ]
    (ulimit -v 400000 && "$RT" -o "$O" "$F/materials.txt" 2>"$TMP/stderr")
    rc=$?
    check "a million materials (a 70 MB file) in bounded memory (ulimit -v 400 MB)" [ $rc -eq 0 ]
    # read in 8 parts whatever the machine: a part's thread that allocates
    # gets a malloc arena (64 MB of address space) of its own
    (ulimit -v 400000 && "$RT" -j8 -o "$O" "$F/materials.txt" 2>"$TMP/stderr")
    rc=$?
    check "a million materials on 8 threads in bounded memory (ulimit -v 400 MB)" [ $rc -eq 0 ]
    (ulimit -v 60000 && "$RT" -o "$O" "$F/materials.txt" 2>"$TMP/stderr")
    rc=$?
    check "scene allocation fails (ulimit -v 60 MB): exit 1, 'memory'" \
        [ $rc -eq 1 -a "$(grep -c memory "$TMP/stderr")" -ge 1 ]
    (ulimit -v 300000 && "$RT" -o "$O" "$F/garbage.txt" 2>"$TMP/stderr")
    rc=$?
    check "10 million lines of garbage in bounded memory (ulimit -v 300 MB)" [ $rc -eq 1 ]
    O=$(fresh fault-out)
    (ulimit -v 400000 && "$RT" -j 64 -o "$O" "$S1" 2>"$TMP/stderr")
    rc=$?
    cmp -s "$O/p01_single_sphere_0.ppm" "$REF/p01_single_sphere_0.ppm"
    same=$?
    check "-j 64 with too little memory for 64 thread stacks: fewer threads, same bytes" \
        [ $rc -eq 0 -a $same -eq 0 ]
fi

echo "$npass passed, $nfail failed"
[ $nfail -eq 0 ]
