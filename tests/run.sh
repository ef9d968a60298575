#!/bin/sh
# tests/run.sh - the test loop: every rule of SPEC.md that output can show.
#
#   sh tests/run.sh [./raytracer]
#
# One line per case ("ok" or "FAIL"), then "N passed, N failed"; exit 1 on
# any failure. Needs a POSIX shell, cmp and the programs `make test` builds
# (ppmdiff beside the raytracer, and the unit tests of UNITS). SKIP_ULIMIT_V=1 skips
# the cases run under `ulimit -v` (sanitizers cannot start there).

RT=${1:-./raytracer}
case $RT in /*) ;; *) RT=$(pwd)/$RT ;; esac
T=$(cd "$(dirname "$0")" && pwd)
DIFF=$(dirname "$RT")/ppmdiff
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

UNITS="test_scene test_trace test_mem test_png"
for tool in "$DIFF" "$T/waitsig" "$T/raytracer_hooks" $(for u in $UNITS; do echo "$T/$u"; done); do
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

# ------------------------------------------------------------- PNG (§9)
# The encoder's images read back by netpbm's pngtopnm, a decoder written
# elsewhere: exactly the pixels encoded. The edge cases (one pixel, one row,
# one column, a 2^14-wide row, one colour, noise, far repeats) come from
# test_png, which writes each image beside its PNG; then every reference image.
if command -v pngtopnm >/dev/null 2>&1; then
    P=$(fresh png)
    if "$T/test_png" --write "$P"; then
        for f in "$P"/*.ppm; do
            b=${f%.ppm}
            pngtopnm "$b.png" >"$b.back" 2>"$TMP/stderr"
            check "png $(basename "$b") ($(wc -c <"$b.png") bytes): pngtopnm gives back its pixels" \
                cmp -s "$b.back" "$f"
        done
    else
        fail "png: test_png --write $P"
    fi
    ok=1
    for e in "$T"/expected/*.ppm; do
        b=$P/$(basename "$e" .ppm)
        if ! "$T/test_png" --encode -j 2 "$e" "$b.png" || ! pngtopnm "$b.png" >"$b.back" 2>/dev/null ||
            ! cmp -s "$b.back" "$e"; then
            ok=0
            fail "png of $(basename "$e"): pngtopnm does not give back its pixels"
        fi
    done
    check "png: every reference image through pngtopnm, the same pixels" [ $ok = 1 ]
else
    echo "skip png: pngtopnm is not installed (netpbm)"
fi

# --------------------------------------------------------- ppmdiff (§9)
# Images written here by printf, with known differences. A (P3, comments in
# the header) against B: pixel 0 equal, pixel 1 red +3, pixel 2 green -1,
# pixel 3 blue +10. So max=10; with T=2 pixels 1 and 3 are bad: 2 of 4 =
# 50%; squared differences 9 + 1 + 100 = 110 over 12 channels, PSNR =
# 10 log10(255^2 / (110/12)) = 10 log10(7093.6) = 38.51 dB.
D=$(fresh ppmdiff)
printf 'P3\n# a comment\n2 2 # another\n255\n10 20 30  40 50 60\n70 80 90  100 110 120\n' >"$D/a.ppm"
printf 'P3 2 2 255 10 20 30 43 50 60 70 79 90 100 110 130' >"$D/b.ppm"
printf 'P6\n2 2\n255\n\012\024\036\050\062\074\106\120\132\144\156\170' >"$D/a6.ppm"
printf 'P6\n1 4\n255\n\012\024\036\050\062\074\106\120\132\144\156\170' >"$D/a14.ppm"
# pd NAME WANT-EXIT WANT-STDOUT ARGS...: stdout exactly WANT, nothing on stderr
pd() {
    name=$1 want_rc=$2 want_out=$3
    shift 3
    "$DIFF" "$@" >"$TMP/stdout" 2>"$TMP/stderr"
    rc=$?
    check "ppmdiff $name: exit $want_rc, '$want_out'" \
        [ $rc -eq "$want_rc" -a "$(cat "$TMP/stdout")" = "$want_out" -a ! -s "$TMP/stderr" ]
}
pd "A vs B" 1 "max=10 bad=2 (50.0000%) psnr=38.51 dB" "$D/a.ppm" "$D/b.ppm"
pd "B vs A (symmetric)" 1 "max=10 bad=2 (50.0000%) psnr=38.51 dB" "$D/b.ppm" "$D/a.ppm"
pd "--max-bad 0.5: 2 of 4 pass" 0 "max=10 bad=2 (50.0000%) psnr=38.51 dB" --max-bad 0.5 "$D/a.ppm" "$D/b.ppm"
pd "--max-bad=0.49: 2 of 4 fail" 1 "max=10 bad=2 (50.0000%) psnr=38.51 dB" --max-bad=0.49 "$D/a.ppm" "$D/b.ppm"
pd "--tol 3: only pixel 3 bad" 1 "max=10 bad=1 (25.0000%) psnr=38.51 dB" --tol 3 "$D/a.ppm" "$D/b.ppm"
pd "--tol=10: none bad" 0 "max=10 bad=0 (0.0000%) psnr=38.51 dB" --tol=10 "$D/a.ppm" "$D/b.ppm"
pd "P3 vs P6 of the same pixels" 0 "max=0 bad=0 (0.0000%) psnr=inf dB" "$D/a.ppm" "$D/a6.ppm"
pd "size mismatch" 1 "size 2x2 vs 1x4" "$D/a6.ppm" "$D/a14.ppm"
# --diff: bad pixels red; the others A's grey (77 R + 150 G + 29 B) / 256 / 3:
# pixel 0 (10 20 30) -> 4640 / 256 = 18 -> 6; pixel 2 (70 80 90) -> 78 -> 26
pd "--diff" 1 "max=10 bad=2 (50.0000%) psnr=38.51 dB" --diff "$D/d.ppm" "$D/a.ppm" "$D/b.ppm"
printf 'P6\n2 2\n255\n\006\006\006\377\000\000\032\032\032\377\000\000' >"$D/want_d.ppm"
check "ppmdiff --diff: red where bad, dimmed grey elsewhere" cmp -s "$D/d.ppm" "$D/want_d.ppm"
"$DIFF" --help >"$TMP/stdout" 2>"$TMP/stderr"
rc=$?
check "ppmdiff --help: usage on stdout, exit 0" \
    [ $rc -eq 0 -a ! -s "$TMP/stderr" -a "$(grep -c -e --tol -e --max-bad -e --diff "$TMP/stdout")" -ge 3 ]
# bad input: exit 2, a message naming the file, nothing on stdout
printf 'P6\n2 2\n255\n\012\024\036\050\062' >"$D/truncated.ppm"
printf 'P6\n1 1\n65535\n\000\001\000\002\000\003' >"$D/deep.ppm"
printf 'P5\n2 2\n255\n\001\002\003\004' >"$D/gray.pgm"
printf 'P3 1 1 255 1 2 256' >"$D/big_value.ppm"
printf 'P3 1 2 255 1 2 3 4 5' >"$D/short_plain.ppm"
printf 'P6\n2 2\n255\n\012\024\036\050\062\074\106\120\132\144\156\170\000' >"$D/long.ppm"
printf 'P6\n0 2\n255\n' >"$D/zero_width.ppm"
printf 'P6\n2x2\n255\n' >"$D/bad_header.ppm"
: >"$D/empty.ppm"
for f in truncated.ppm deep.ppm gray.pgm big_value.ppm short_plain.ppm long.ppm zero_width.ppm \
         bad_header.ppm empty.ppm . no_such.ppm; do
    "$DIFF" "$D/a6.ppm" "$D/$f" >"$TMP/stdout" 2>"$TMP/stderr"
    rc=$?
    check "ppmdiff bad file '$f': exit 2, '$D/$f: error: ...'" \
        [ $rc -eq 2 -a ! -s "$TMP/stdout" -a "$(grep -c "^$D/$f: error: " "$TMP/stderr")" -eq 1 ]
done
for bad in "--tol -1" "--tol 256" "--tol x" "--tol 1.5" "--tol" "--max-bad 2" "--max-bad x" \
           "--max-bad -0.1" "--max-bad=" "--diff=" "--bogus" "-t 2"; do
    # shellcheck disable=SC2086
    "$DIFF" $bad "$D/a.ppm" "$D/b.ppm" >"$TMP/stdout" 2>"$TMP/stderr"
    rc=$?
    check "ppmdiff usage error '$bad': exit 2, a message, nothing on stdout" \
        [ $rc -eq 2 -a -s "$TMP/stderr" -a ! -s "$TMP/stdout" ]
done
"$DIFF" "$D/a.ppm" >/dev/null 2>&1
rc=$?
check "ppmdiff with one image: exit 2" [ $rc -eq 2 ]
"$DIFF" "$D/a.ppm" "$D/b.ppm" "$D/a6.ppm" >/dev/null 2>&1
rc=$?
check "ppmdiff with three images: exit 2" [ $rc -eq 2 ]
"$DIFF" --diff "$TMP/no/such/dir/d.ppm" "$D/a.ppm" "$D/b.ppm" >/dev/null 2>"$TMP/stderr"
rc=$?
check "ppmdiff --diff into a missing directory: exit 2, the path named" \
    [ $rc -eq 2 -a "$(grep -c "$TMP/no/such/dir/d.ppm" "$TMP/stderr")" -eq 1 ]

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
check "--help names every option" sh -c "for o in -j --threads -o --output-dir -q --quiet --stats --spp --format --png --camera -h --help --version; do grep -q -e \"\$o\" '$TMP/stdout' || exit 1; done"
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

# §2 temporary names: short (.rt-PID-K.tmp), so an image name of any legal
# length can be written; stems giving image names of 241, 247 and 255 bytes
O=$(fresh namemax)
for len in 241 247 255; do
    stem=$(awk -v n=$((len - 6)) 'BEGIN { while (n-- > 0) printf "n"; }')
    cp "$S1" "$O/$stem.txt"
    "$RT" "$O/$stem.txt" 2>"$TMP/stderr"
    rc=$?
    cmp -s "$O/${stem}_0.ppm" "$REF/p01_single_sphere_0.ppm"
    same=$?
    check "an image name of $len bytes (NAME_MAX 255) is written, no temporary left" \
        [ $rc -eq 0 -a $same -eq 0 -a ! -s "$TMP/stderr" -a "$(ls -A "$O" | grep -c tmp)" -eq 0 ]
    rm -f "$O/$stem.txt" "$O/${stem}_0.ppm"
done

# §2 signals: SIGINT, SIGTERM or SIGHUP while an image is written remove
# its temporary file, and the program dies of that signal. The test build
# (raytracer_hooks) holds its first temporary file open and writes its PID
# to a marker then, so each signal is sent inside that window; waitsig
# tells death by the signal from an exit status.
HOOKS=$T/raytracer_hooks
# sig_case SIG OLD IMAGE ARGS...: SIG inside the window; OLD 1: IMAGE there before
sig_case() {
    sig=$1 old=$2 img=$3
    shift 3
    O=$(fresh sig)
    rm -f "$TMP/marker"
    [ "$old" = 1 ] && printf 'old' >"$O/$img"
    RAYTRACER_TEST_HOLD=$TMP/marker "$T/waitsig" "$HOOKS" -q -o "$O" "$@" "$S1" \
        >"$TMP/how" 2>"$TMP/stderr" &
    w=$!
    n=0
    while [ ! -s "$TMP/marker" ] && [ $n -lt 1000 ]; do sleep 0.01; n=$((n + 1)); done
    held=$(ls -A "$O" | grep -c '^\.rt-[0-9]*-0\.tmp$')
    [ -s "$TMP/marker" ] && kill -"$sig" "$(cat "$TMP/marker")"
    wait $w
    what="SIG$sig while $img is written"
    if [ "$old" = 1 ]; then left=$img what="$what over an old one"; else left=; fi
    check "$what${1:+ ($*)}: died of SIG$sig, no temporary file left, the old image as it was" \
        [ "$held" = 1 -a "$(cat "$TMP/how")" = "signal $sig" -a "$(ls -A "$O")" = "$left" -a \
          "$(cat "$O/$img" 2>/dev/null)" = "$(printf '%s' "${left:+old}")" ]
}
for sig in INT TERM HUP; do sig_case $sig 1 p01_single_sphere_0.ppm; done
sig_case TERM 0 p01_single_sphere_0.ppm
sig_case INT 1 p01_single_sphere_0.png --png
# a signal with no image being written dies of it too (the stop of the
# signal thread at the end does not swallow one)
O=$(fresh sig)
"$T/waitsig" "$RT" -q -o "$O" "$S1" >"$TMP/how"
check "waitsig: a normal run is 'exit 0'" [ "$(cat "$TMP/how")" = "exit 0" ]

# §2 collisions: two images of one call with the same path (directory by
# device and inode, and name) - the later scene is an error naming the
# earlier one, none of its images is written, the earlier image stays, the
# scenes after it still render
C=$(fresh clash)
mkdir -p "$C/a" "$C/b" "$C/out"
cp "$S1" "$C/a/x.txt"
{ cat "$S2"; echo; grep '^C ' "$S2" | sed 's/^C 0 /C 5 /'; } >"$C/b/x.txt"
"$RT" -o "$C/out" "$C/a/x.txt" "$C/b/x.txt" "$T/scenes/p02_ambient_only.txt" >"$TMP/stdout" 2>"$TMP/stderr"
rc=$?
check "-o out a/x.txt b/x.txt: exit 1, out/x_0.ppm is a's, b's x_5 not written, the next scene written" \
    [ $rc -eq 1 -a "$(ls "$C/out" | tr '\n' ' ')" = "p02_ambient_only_0.ppm x_0.ppm " ] &&
    cmp -s "$C/out/x_0.ppm" "$REF/p01_single_sphere_0.ppm"
check "-o out a/x.txt b/x.txt: one message, on b, naming a" \
    [ "$(cat "$TMP/stderr")" = "$C/b/x.txt: error: $C/out/x_0.ppm is the same file as an image of $C/a/x.txt; no image of this scene is written" ]
cp "$S2" "$C/a/x.scene"
(cd "$C/a" && "$RT" x.txt x.scene 2>"$TMP/stderr")
rc=$?
check "x.txt beside x.scene: exit 1, x_0.ppm is x.txt's, the message names x.txt" \
    [ $rc -eq 1 -a "$(ls "$C/a" | tr '\n' ' ')" = "x.scene x.txt x_0.ppm " -a \
      "$(cat "$TMP/stderr")" = "x.scene: error: x_0.ppm is the same file as an image of x.txt; no image of this scene is written" ] &&
    cmp -s "$C/a/x_0.ppm" "$REF/p01_single_sphere_0.ppm"
rm -f "$C/a/x_0.ppm"
ln -s a "$C/link"
(cd "$C" && "$RT" a/x.txt link/x.scene 2>"$TMP/stderr")
rc=$?
check "the same directory through a symlink (a/x.txt, link/x.scene): exit 1" \
    [ $rc -eq 1 -a "$(grep -c 'same file as an image of a/x.txt' "$TMP/stderr")" -eq 1 ] &&
    cmp -s "$C/a/x_0.ppm" "$REF/p01_single_sphere_0.ppm"
rm -rf "$C/out"/*
"$RT" -o "$C/out" "$S1" "$S1" 2>"$TMP/stderr"
rc=$?
check "the same scene twice: exit 1, the image written once" \
    [ $rc -eq 1 -a "$(ls "$C/out")" = p01_single_sphere_0.ppm -a "$(wc -l <"$TMP/stderr")" -eq 1 ]
rm -rf "$C/out"/* "$C/a/x_0.ppm"
"$RT" "$C/a/x.txt" "$C/b/x.txt" 2>"$TMP/stderr"
rc=$?
check "a/x.txt b/x.txt beside themselves: no collision, all written" \
    [ $rc -eq 0 -a ! -s "$TMP/stderr" -a -f "$C/a/x_0.ppm" -a -f "$C/b/x_0.ppm" -a -f "$C/b/x_5.ppm" ]
rm -f "$C/a/x_0.ppm"
"$RT" -o "$C/out" "$C/a/x.txt" "$T/invalid/radius_zero.txt" "$C/b/x.txt" 2>/dev/null
rc=$?
check "an image that failed is no collision: a failed scene, then a good one" [ $rc -eq 1 -a -f "$C/out/x_0.ppm" ]

# §9 --camera LIST: a set of indices and ranges, the images those of the
# full render (p16_multi_cam has cameras 12, 0, 7; s06_camera_names 7, -1, 3)
MC=$T/scenes/p16_multi_cam.txt
CN=$T/scenes/s06_camera_names.txt
# cam_case LIST SCENE IMAGES...: exit 0, exactly IMAGES written, same bytes
cam_case() {
    list=$1 scene=$2
    shift 2
    O=$(fresh cam)
    "$RT" -q -o "$O" --camera "$list" "$scene" 2>"$TMP/stderr"
    rc=$?
    ok=1
    [ $rc -eq 0 -a ! -s "$TMP/stderr" -a "$(ls "$O" | tr '\n' ' ')" = "$* " ] || ok=0
    for f in "$@"; do cmp -s "$O/$f" "$REF/$f" || ok=0; done
    check "--camera '$list' on $(basename "$scene"): $*" [ $ok = 1 ]
}
cam_case 7,12 "$MC" p16_multi_cam_12.ppm p16_multi_cam_7.ppm
cam_case 0:9 "$MC" p16_multi_cam_0.ppm p16_multi_cam_7.ppm
cam_case 7,7,7:7,+7 "$MC" p16_multi_cam_7.ppm
cam_case -100:100 "$MC" p16_multi_cam_0.ppm p16_multi_cam_12.ppm p16_multi_cam_7.ppm
cam_case -1 "$CN" s06_camera_names_-1.ppm
cam_case -2:2 "$CN" s06_camera_names_-1.ppm
cam_case -1:3,-2147483648:-1,7:2147483647 "$CN" s06_camera_names_-1.ppm s06_camera_names_3.ppm s06_camera_names_7.ppm
O=$(fresh cam)
"$RT" -q -o "$O" --camera=-1 "$CN"
check "--camera=-1: the same as --camera -1" [ "$(ls "$O")" = s06_camera_names_-1.ppm ]
# a lone index the scene lacks, or a range selecting none: that scene's
# error, found before the grid is built (no build= line), the others rendered
O=$(fresh cam)
"$RT" -q --stats -o "$O" --camera 5,7 "$MC" "$CN" 2>"$TMP/stderr"
rc=$?
check "--camera 5,7 on two scenes without camera 5: exit 1, nothing written" [ $rc -eq 1 -a -z "$(ls "$O")" ]
check "--camera 5,7: 'PATH: error: no camera 5' for each, before the grid (no build= line)" \
    [ "$(grep -v '^stats: ' "$TMP/stderr" | tr '\n' '|')" = "$MC: error: no camera 5|$CN: error: no camera 5|" -a \
      "$(grep -c 'build=' "$TMP/stderr")" -eq 0 ]
"$RT" -q -o "$O" --camera 12 "$MC" "$CN" 2>"$TMP/stderr"
rc=$?
check "--camera 12: s06 has none (its error), p16's written" \
    [ $rc -eq 1 -a "$(ls "$O")" = p16_multi_cam_12.ppm -a "$(cat "$TMP/stderr")" = "$CN: error: no camera 12" ]
O=$(fresh cam)
"$RT" -q -o "$O" --camera 8:11,13:20,7 "$MC" "$CN" 2>"$TMP/stderr"
rc=$?
check "--camera 8:11,13:20,7: 'no camera in 8:11' and '... 13:20' for each scene, nothing written" \
    [ $rc -eq 1 -a -z "$(ls "$O")" -a \
      "$(cat "$TMP/stderr" | tr '\n' '|')" = "$MC: error: no camera in 8:11|$MC: error: no camera in 13:20|$CN: error: no camera in 8:11|$CN: error: no camera in 13:20|" ]
"$RT" -q -o "$O" --camera -4 "$CN" 2>"$TMP/stderr"
rc=$?
check "--camera -4 takes -4 as its list: 'no camera -4'" \
    [ $rc -eq 1 -a "$(cat "$TMP/stderr")" = "$CN: error: no camera -4" ]
# bad_lists OPTION LIST...: each a usage error naming OPTION, nothing written
bad_lists() {
    opt=$1
    shift
    for bad in "$@"; do
        O=$(fresh badlist)
        "$RT" -q -o "$O" "$opt" "$bad" "$MC" >"$TMP/stdout" 2>"$TMP/stderr"
        rc=$?
        check "usage error $opt '$bad': exit 2, a message naming $opt, nothing written" \
            [ $rc -eq 2 -a "$(grep -c -e "$opt" "$TMP/stderr")" -ge 1 -a -z "$(ls "$O")" -a ! -s "$TMP/stdout" ]
    done
    "$RT" -q "$opt" >/dev/null 2>&1
    check "$opt without a list: exit 2" [ $? -eq 2 ]
}
bad_lists --camera "" "3:1" "1,,2" "9999999999" "-2147483649" "1," ",1" "x" "1:" ":3" "1:2:3" "1 2" "0x1"

# §9 --format LIST, --png: PNG beside or instead of the PPM, through the
# same temporary-and-rename path; netpbm's pngtopnm (a decoder written
# elsewhere) gives back exactly the PPM's bytes
if command -v pngtopnm >/dev/null 2>&1; then
    P=$(fresh fmt)
    ok=1 n=0
    for s in $SCENES; do "$RT" -q -o "$P" --format ppm,png "$s" || ok=0; done
    for f in "$REF"/*.ppm; do
        b=$(basename "$f" .ppm)
        n=$((n + 1))
        cmp -s "$f" "$P/$b.ppm" || { ok=0; fail "--format ppm,png: $b.ppm differs from the PPM alone"; }
        pngtopnm "$P/$b.png" 2>/dev/null | cmp -s - "$f" ||
            { ok=0; fail "--format ppm,png: pngtopnm $b.png differs from the PPM"; }
    done
    check "--format ppm,png on every scene: $n PPMs as without it, $n PNGs that pngtopnm reads back to them" \
        [ $ok = 1 -a "$(ls "$P" | wc -l)" -eq $((2 * n)) ]
else
    echo "skip --format ppm,png against pngtopnm: pngtopnm is not installed (netpbm)"
fi
O=$(fresh fmt)
"$RT" -q -o "$O" --png "$MC"
check "--png: only the PNGs, one per camera" \
    [ "$(ls "$O" | tr '\n' ' ')" = "p16_multi_cam_0.png p16_multi_cam_12.png p16_multi_cam_7.png " ]
O2=$(fresh fmt2)
"$RT" -q -o "$O2" --format=png "$MC"
check "--png = --format=png: the same bytes" sh -c "for f in '$O'/*; do cmp -s \"\$f\" '$O2'/\$(basename \"\$f\") || exit 1; done"
O=$(fresh fmt)
"$RT" -q -o "$O" --format png,ppm,png --camera 7 "$MC"
check "--format png,ppm,png: one PPM and one PNG" [ "$(ls "$O" | tr '\n' ' ')" = "p16_multi_cam_7.png p16_multi_cam_7.ppm " ]
O=$(fresh fmt)
"$RT" -q -o "$O" --png --format ppm --camera 7 "$MC"
check "--png then --format ppm: the last counts" [ "$(ls "$O")" = p16_multi_cam_7.ppm ]
bad_lists --format gif "" "ppm," ",png" "ppm,,png" PPM "ppm png" "ppm,gif"
# write faults: no file left for the PNG as for the PPM; the p01 PNG is
# about 6 KB, its PPM 49 KB, so 20 blocks of 512 bytes fit the PNG only
O=$(fresh fmt)
(ulimit -f 20 && "$RT" -o "$O" --format ppm,png "$S1" 2>"$TMP/stderr")
rc=$?
check "ulimit -f between the two sizes: exit 1, the PPM's error, the PNG written, nothing else" \
    [ $rc -eq 1 -a "$(ls -A "$O")" = p01_single_sphere_0.png -a "$(wc -l <"$TMP/stderr")" -eq 1 -a \
      "$(grep -c 'p01_single_sphere_0.ppm: File too large' "$TMP/stderr")" -eq 1 ]
O=$(fresh fmt)
(ulimit -f 4 && "$RT" -o "$O" --png "$S1" 2>"$TMP/stderr")
rc=$?
check "--png under ulimit -f 4: exit 1, an error naming the PNG, no file left" \
    [ $rc -eq 1 -a -z "$(ls -A "$O")" -a "$(grep -c 'p01_single_sphere_0.png: File too large' "$TMP/stderr")" -eq 1 ]
O=$(fresh fmt)
chmod 555 "$O"
if [ "$(id -u)" = 0 ]; then ro=/proc; else ro=$O; fi
"$RT" -o "$ro" --png "$S1" 2>"$TMP/stderr"
rc=$?
check "--png into a directory not writable ($ro): exit 1, the path named, nothing written" \
    [ $rc -eq 1 -a "$(grep -c "$ro/p01_single_sphere_0.png" "$TMP/stderr")" -eq 1 -a -z "$(ls -A "$O")" ]
chmod 755 "$O"
# the collision rule and temporary names cover the PNG too
C=$(fresh clash)
mkdir -p "$C/a" "$C/b" "$C/out"
cp "$S1" "$C/a/x.txt"
cp "$S2" "$C/b/x.txt"
"$RT" -o "$C/out" --format ppm,png "$C/a/x.txt" "$C/b/x.txt" 2>"$TMP/stderr"
rc=$?
check "--format ppm,png -o out a/x.txt b/x.txt: exit 1, a's two images, b named" \
    [ $rc -eq 1 -a "$(ls "$C/out" | tr '\n' ' ')" = "x_0.png x_0.ppm " -a \
      "$(grep -c "^$C/b/x.txt: error: .* an image of $C/a/x.txt" "$TMP/stderr")" -eq 1 ] &&
    cmp -s "$C/out/x_0.ppm" "$REF/p01_single_sphere_0.ppm"
C=$(fresh clash)
cp "$S1" "$C/x.txt"
cp "$S2" "$C/x.scene"
(ulimit -f 20 && cd "$C" && "$RT" --format ppm,png x.txt x.scene 2>"$TMP/stderr")
rc=$?
check "x.txt's PPM failed, its PNG written: x.scene collides on x_0.png" \
    [ $rc -eq 1 -a "$(ls "$C" | tr '\n' ' ')" = "x.scene x.txt x_0.png " -a \
      "$(grep -c "^x.scene: error: x_0.png is the same file as an image of x.txt" "$TMP/stderr")" -eq 1 ]
O=$(fresh namemax)
stem=$(awk 'BEGIN { for (n = 249; n > 0; n--) printf "n"; }')
cp "$S1" "$O/$stem.txt"
"$RT" --format ppm,png "$O/$stem.txt" 2>"$TMP/stderr"
rc=$?
check "--format ppm,png with 255-byte image names: both written" \
    [ $rc -eq 0 -a -f "$O/${stem}_0.ppm" -a -f "$O/${stem}_0.png" -a "$(ls -A "$O" | wc -l)" -eq 3 ]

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

# ---------------------------------------------------- supersampling (§9)
# --spp N: the mean of each pixel's N samples, from the rule. A scene whose
# image is 3 (or 2) times as wide and high has a pixel at each sample of a
# 9 (4) sample pixel (at 2, bit for bit the same rays), so its image,
# averaged in 3x3 (2x2) blocks (tests/downsample), is the --spp 9 (4)
# image, but for rounding: its pixels are rounded bytes, each half a level
# off at most, so the two differ by a level at most. That holds only where
# no sample is clamped, so the scenes are dimmed (radiance is linear in the
# lights, the ambient light and the background, §7) and downsample refuses
# an image with a 255. The scenes have edges of every kind: silhouettes,
# shadows, reflections, refractions, mirrored and non-square images.
DOWN=$T/downsample
SPP=$(fresh spp)
# scale_scene K F: the plain-syntax scene on stdin with its image K times as
# wide and high and its lights, ambient light and background F times as bright
scale_scene() {
    awk -v k="$1" -v f="$2" '
    function dim(i,   s) { s = $i; gsub(/[()]/, "", s); s *= f
        if ($i ~ /^\(/) s = "(" s
        if ($i ~ /\)$/) s = s ")"
        $i = s }
    $1 == "G" { $2 *= k; $3 *= k; for (i = 5; i <= 10; i++) dim(i) }
    $1 == "L" { for (i = 5; i <= 7; i++) dim(i) }
    { print }'
}
for st in p03_coloured_lights p06_closed_mesh p09_glass_sphere p13_coloured_attenuation \
          p16_multi_cam p17_off_axis p21_nonsquare s02_mirrored_plane s08_two_faced_glass; do
    scale_scene 1 0.25 <"$T/scenes/$st.txt" >"$SPP/$st.txt"
    scale_scene 2 0.25 <"$T/scenes/$st.txt" >"$SPP/${st}_x2.txt"
    scale_scene 3 0.25 <"$T/scenes/$st.txt" >"$SPP/${st}_x3.txt"
    mkdir -p "$SPP/n4" "$SPP/n9"
    "$RT" -q --stats -o "$SPP" "$SPP/${st}_x2.txt" 2>"$TMP/stats_x2" &&
        "$RT" -q -o "$SPP" "$SPP/${st}_x3.txt" &&
        "$RT" -q --stats --spp 4 -o "$SPP/n4" "$SPP/$st.txt" 2>"$TMP/stats_n4" &&
        "$RT" -q --spp 9 -o "$SPP/n9" "$SPP/$st.txt" || fail "spp renders of $st"
    for f in "$SPP"/n9/"$st"_*.ppm; do
        cam=${f##*_}
        for k in 2 3; do
            n=$((k * k))
            if "$DOWN" $k "$SPP/${st}_x${k}_$cam" "$SPP/down.ppm" 2>"$TMP/stderr"; then
                if [ $k = 2 ]; then r=$("$DIFF" --tol 1 --max-bad 0 "$SPP/n4/${st}_$cam" "$SPP/down.ppm")
                else r=$("$DIFF" "$SPP/n9/${st}_$cam" "$SPP/down.ppm"); fi
                check "--spp $n = the ${k}x-size image in ${k}x$k means: ${st}_$cam ($r)" [ $? -eq 0 ]
            else
                fail "--spp $n: ${st}_$cam" "$(cat "$TMP/stderr")"
            fi
        done
    done
    # the same rays as the 2x-size image, so the same count, camera by camera
    r4=$(sed -n 's/.*camera \(.*\): .* rays=\([0-9]*\) .*/\1 \2/p' "$TMP/stats_n4" | tr '\n' ' ')
    r2=$(sed -n 's/.*camera \(.*\): .* rays=\([0-9]*\) .*/\1 \2/p' "$TMP/stats_x2" | tr '\n' ' ')
    check "--spp 4 rays= that of the 2x-size image: $st ($r4)" [ -n "$r4" -a "$r4" = "$r2" ]
done
# §9: the mean is taken before clamping: the left half of the view an
# ambient-only surface of radiance 400, the right half background 0, so two
# of each row of samples see 400 at 4, 16 and 256 samples: 200 (clamping
# first gives 128)
cat >"$SPP/half.txt" <<'EOF'
G 1 1 0 (0 0 0) (400 400 400)
C 0 (0 0 0) (0 0 -1) (0 1 0) -1 1 -1 1 1 0 100
M 0 (1 1 1) (0 0 0) (0 0 0) 1 (0 0 0) 1 (1 1 1)
T (-100 -100 -5) (0 -100 -5) (0 100 -5) 0
T (-100 -100 -5) (0 100 -5) (-100 100 -5) 0
EOF
solid_ppm 1 1 200 200 200 >"$SPP/want.ppm"
for n in 4 16 256; do
    mkdir -p "$SPP/h$n"
    "$RT" -q --spp $n -o "$SPP/h$n" "$SPP/half.txt"
    check "--spp $n: the mean before clamping, (400 + 400 + 0 + 0) / 4 -> 200" \
        cmp -s "$SPP/h$n/half_0.ppm" "$SPP/want.ppm"
done
# §9: the bytes do not depend on -j; --spp 1 is the default
for s in $SCENES; do
    stem=$(basename "$s" .txt)
    D1=$(fresh spp-j1)
    D7=$(fresh spp-j7)
    "$RT" -q -j1 --spp 4 -o "$D1" "$s" && "$RT" -q -j7 --spp=4 -o "$D7" "$s"
    ok=$?
    for f in "$D1"/*.ppm; do cmp -s "$f" "$D7/$(basename "$f")" || ok=1; done
    check "--spp 4 -j1 -j7 same bytes: $stem" [ $ok = 0 -a "$(ls "$D1" | wc -l)" -eq "$(ls "$REF"/"$stem"_*.ppm | wc -l)" ]
    D1=$(fresh spp-1)
    "$RT" -q --spp 1 -o "$D1" "$s"
    ok=$?
    for f in "$REF"/"$stem"_*.ppm; do cmp -s "$f" "$D1/$(basename "$f")" || ok=1; done
    check "--spp 1 = the default, same bytes: $stem" [ $ok = 0 ]
done
for st in p09_glass_sphere p13_coloured_attenuation p16_multi_cam s10_shadow_bundles; do
    D1=$(fresh spp-j1)
    D7=$(fresh spp-j7)
    "$RT" -q -j1 --spp 16 -o "$D1" "$T/scenes/$st.txt" && "$RT" -q -j7 --spp 16 -o "$D7" "$T/scenes/$st.txt"
    ok=$?
    for f in "$D1"/*.ppm; do cmp -s "$f" "$D7/$(basename "$f")" || ok=1; done
    check "--spp 16 -j1 -j7 same bytes: $st" [ $ok = 0 -a -n "$(ls "$D1")" ]
done
for bad in "--spp 0" "--spp 8" "--spp 289" "--spp x" "--spp 257" "--spp -4" "--spp +4" "--spp 4x" \
           "--spp=" "--spp= 4" "--spp"; do
    D=$(fresh spp-bad)
    # shellcheck disable=SC2086
    "$RT" -o "$D" $bad "$S1" >"$TMP/stdout" 2>"$TMP/stderr"
    rc=$?
    check "usage error '$bad': exit 2, a message naming --spp, nothing written" \
        [ $rc -eq 2 -a "$(grep -c -e --spp "$TMP/stderr")" -ge 1 -a ! -s "$TMP/stdout" -a -z "$(ls -A "$D")" ]
done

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
# a scene from a pipe or a FIFO, read in pieces as it arrives
O=$(fresh fault-out)
cat "$S1" | "$RT" -o "$O" /dev/stdin
check "a scene from a pipe is read like its file" cmp -s "$O/stdin_0.ppm" "$REF/p01_single_sphere_0.ppm"
rm -f "$F/fifo.txt"
if mkfifo "$F/fifo.txt" 2>/dev/null; then
    cat "$S1" >"$F/fifo.txt" & wpid=$!
    "$RT" -o "$O" "$F/fifo.txt" 2>"$TMP/stderr"
    rc=$?
    kill $wpid 2>/dev/null; wait $wpid 2>/dev/null
    cmp -s "$O/fifo_0.ppm" "$REF/p01_single_sphere_0.ppm"
    same=$?
    check "a scene from a FIFO is read like its file" [ $rc -eq 0 -a $same -eq 0 ]
    rm -f "$F/fifo.txt"
fi
# §4: an input that starts with a NUL stops at once, endless or not: a
# device, and a pipe that never ends (under ulimit -v where it can run, so
# reading to the end fails for want of memory, not by a hang)
if [ -z "${SKIP_ULIMIT_V:-}" ]; then lim="ulimit -v 200000 &&"; else lim=; fi
(eval "$lim" '"$RT" -j2 -o "$O" /dev/zero 2>"$TMP/stderr"')
rc=$?
check "/dev/zero as a scene: exit 1, the NUL on line 1, at once" \
    [ $rc -eq 1 -a "$(cat "$TMP/stderr")" = "/dev/zero:1: error: NUL byte in the file (not a text scene?)" ]
(eval "$lim" 'cat /dev/zero | "$RT" -j2 -o "$O" /dev/stdin 2>"$TMP/stderr"')
rc=$?
check "an endless pipe of NUL bytes: exit 1, the NUL on line 1, at once" \
    [ $rc -eq 1 -a "$(cat "$TMP/stderr")" = "/dev/stdin:1: error: NUL byte in the file (not a text scene?)" ]
{ cat "$S1"; printf 'S (0 0 -5) 1 0\000'; } | "$RT" -o "$O" /dev/stdin 2>"$TMP/stderr"
rc=$?
n=$(($(wc -l <"$S1") + 1))
check "a pipe with a NUL after the scene: exit 1, the NUL on its line ($n)" \
    [ $rc -eq 1 -a "$(cat "$TMP/stderr")" = "/dev/stdin:$n: error: NUL byte in the file (not a text scene?)" ]
{ cat "$S1"; echo 'S (0 0 -5) 1 9'; } | "$RT" -o "$O" /dev/stdin 2>"$TMP/stderr"
rc=$?
check "a pipe: an undefined material found on its line ($n), the pipe not read again" \
    [ $rc -eq 1 -a "$(cat "$TMP/stderr")" = "/dev/stdin:$n: error: S: material 9 is not defined (no M entry)" ]

# §4: a scene file that changes size while it is read. tests/raytracer_hooks
# pauses after the first piece of the file is read (RAYTRACER_TEST_PAUSE: it
# creates the marker, then waits until it is removed); the file is cut or
# grown there. A 5 MB file: on -j2 it is read whole on the threads (where
# mapping it was killed by SIGBUS), on -j1 in pieces.
HOOKS=$T/raytracer_hooks
if [ -x "$HOOKS" ]; then
    awk 'BEGIN { print "G 16 16 0 (0 0 0) (30 30 30)"
                 print "C 0 (0 0 10) (0 0 -1) (0 1 0) -0.5 0.5 -0.5 0.5 1 0 1e9"
                 print "M 0 (50 50 50) (200 180 160) (100 100 100) 20 (0 0 0) 1 (1 1 1)"
                 for (i = 0; i < 120000; i++) printf "T (%d.001 0.5 -3) (%d.5 0.25 -3) (%d.2 1.75 -3) 0\n", i, i, i }' >"$F/change.orig"
    for j in 2 1; do
        for how in shrink grow; do
            cp "$F/change.orig" "$F/change.txt"
            M=$F/pause.marker
            rm -f "$M"
            RAYTRACER_TEST_PAUSE=$M "$HOOKS" -q -j$j -o "$O" "$F/change.txt" 2>"$TMP/stderr" & pid=$!
            k=0
            while [ ! -e "$M" ] && [ $k -lt 300 ] && kill -0 $pid 2>/dev/null; do sleep 0.1; k=$((k + 1)); done
            hit=no
            if [ -e "$M" ]; then
                hit=yes
                if [ $how = shrink ]; then truncate -s 4096 "$F/change.txt"
                else echo 'S (0 0 -5) 1 0' >>"$F/change.txt"; fi
                rm -f "$M"
            fi
            wait $pid
            rc=$?
            check "a file that ${how}s while it is read (-j$j): paused there ($hit), exit 1 ($rc), 'the file changed'" \
                [ $hit = yes -a $rc -eq 1 -a "$(cat "$TMP/stderr")" = "$F/change.txt: error: the file changed while it was read" ]
        done
    done
    rm -f "$F/change.orig" "$F/change.txt"
else
    fail "tests/raytracer_hooks is not built: run 'make test'"
fi
yes 'this is not a scene line' | head -n 10000000 >"$F/garbage.txt"
run_fault "10 million lines of garbage" 1 "$F/garbage.txt"
check "10 million lines of garbage: 20 errors, then too many errors" \
    [ "$(grep -c ': error: unknown entry type' "$TMP/stderr")" -eq 20 ]
# §4: paths in messages as given, control bytes as \xNN: one message, one line
P=$(fresh ctlpath)
name=$(printf 'bad\nname\001.txt')
echo 'X 1 2 3' >"$P/$name"
"$RT" -o "$P" "$P/$name" 2>"$TMP/stderr"
rc=$?
check "a scene path with a newline and a control byte: exit 1, one line, written \\x0a and \\x01" \
    [ $rc -eq 1 -a "$(wc -l <"$TMP/stderr")" -eq 1 -a \
      "$(cat "$TMP/stderr")" = "$P/bad\\x0aname\\x01.txt:1: error: unknown entry type 'X' (expected G, C, M, L, S or T)" ]
out=$(printf '%s/no\nsuch\033dir' "$P")
"$RT" -o "$out" "$S1" 2>"$TMP/stderr"
rc=$?
check "an output directory with a newline and ESC that cannot be written: exit 1, one line, \\x0a and \\x1b" \
    [ $rc -eq 1 -a "$(wc -l <"$TMP/stderr")" -eq 1 -a \
      "$(cat "$TMP/stderr")" = "$S1: error: cannot write $P/no\\x0asuch\\x1bdir/p01_single_sphere_0.ppm: No such file or directory" ]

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
