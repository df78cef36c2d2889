#!/bin/sh
# fake solver: answers unsat but also reports an error (a dropped command)
if [ "$1" = "--version" ]; then echo "fake-error 0.1"; exit 0; fi
echo '(error "line 3 column 1: unknown constant c9")'
echo "unsat"
