#!/bin/sh
# fake solver on stdin: echoes every marker but answers no (check-sat)
if [ "$1" = "--version" ]; then echo "fake-stream-markers 0.1"; exit 0; fi
while IFS= read -r line; do
  case "$line" in
    "(echo "*) echo "$line" | sed 's/^(echo "\(.*\)")$/\1/' ;;
  esac
done
