#!/bin/sh
# fake solver reading SMT-LIB on stdin (control): unsat to every (check-sat),
# the string of every (echo "…") printed back, exit 0
if [ "$1" = "--version" ]; then echo "fake-stream-unsat 0.1"; exit 0; fi
while IFS= read -r line; do
  case "$line" in
    *"(check-sat)"*) echo unsat ;;
    "(echo "*) echo "$line" | sed 's/^(echo "\(.*\)")$/\1/' ;;
  esac
done
