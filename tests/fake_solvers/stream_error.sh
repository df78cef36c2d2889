#!/bin/sh
# fake solver on stdin: like stream_unsat.sh, but in a batch (a script with
# echo markers) it reports an error after the first box; a single script
# (no echo) is answered unsat cleanly
if [ "$1" = "--version" ]; then echo "fake-stream-error 0.1"; exit 0; fi
boxes=0
while IFS= read -r line; do
  case "$line" in
    *"(check-sat)"*) echo unsat ;;
    "(echo "*)
      echo "$line" | sed 's/^(echo "\(.*\)")$/\1/'
      boxes=$((boxes+1))
      if [ "$boxes" = 1 ]; then echo '(error "line 9: invalid pop command")'; fi ;;
  esac
done
