#!/bin/sh
# fake solver: prints one unsat, then kills itself with SIGKILL
if [ "$1" = "--version" ]; then echo "fake-suicide 0.1"; exit 0; fi
echo "unsat"
kill -9 $$
