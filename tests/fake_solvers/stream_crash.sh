#!/bin/sh
# fake solver on stdin: answers unsat to everything, then exits with code 3
if [ "$1" = "--version" ]; then echo "fake-stream-crash 0.1"; exit 0; fi
while IFS= read -r line; do
  case "$line" in
    *"(check-sat)"*) echo unsat ;;
    "(echo "*) echo "$line" | sed 's/^(echo "\(.*\)")$/\1/' ;;
  esac
done
exit 3
