#!/bin/sh
# fake dReal 4: replays a real transcript (verify/tests/fixtures/dreal/dreal-4.21.06.2).
# The transcript is $KOOPCERT_FAKE_DREAL_TRANSCRIPT (a path without extension, e.g.
# .../sat) or, if unset, the query file without `.smt2`. With `--model` it prints
# NAME.stdout, without it NAME.nomodel-flag.stdout; NAME.stderr goes to stderr and
# the exit status is the one in NAME.exit.
here=$(dirname "$0")
fixtures="$here/../../verify/tests/fixtures/dreal/dreal-4.21.06.2"
if [ "$1" = "--version" ]; then cat "$fixtures/version.txt"; exit 0; fi
model=no
query=""
for a in "$@"; do
  case "$a" in
    --model) model=yes ;;
    -*) ;;
    *) query="$a" ;;
  esac
done
t="${KOOPCERT_FAKE_DREAL_TRANSCRIPT:-${query%.smt2}}"
[ -f "$query" ] || { echo "fake dreal: no query file '$query'" >&2; exit 1; }
if [ "$model" = yes ]; then cat "$t.stdout"; else cat "$t.nomodel-flag.stdout"; fi
cat "$t.stderr" >&2
code=$(sed -n 's/^exit //p' "$t.exit")
exit "${code:-1}"
