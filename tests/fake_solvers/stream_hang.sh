#!/bin/sh
# fake solver on stdin: answers the first (check-sat) with unsat and echoes
# markers, then never answers the second (a child process keeps the pipes open)
if [ "$1" = "--version" ]; then echo "fake-stream-hang 0.1"; exit 0; fi
n=0
while IFS= read -r line; do
  case "$line" in
    *"(check-sat)"*)
      n=$((n+1))
      if [ "$n" -ge 2 ]; then sleep 1000; fi
      echo unsat ;;
    "(echo "*) echo "$line" | sed 's/^(echo "\(.*\)")$/\1/' ;;
  esac
done
