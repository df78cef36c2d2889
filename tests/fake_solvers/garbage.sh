#!/bin/sh
# fake solver: answers --version, then prints output that is not SMT-LIB
if [ "$1" = "--version" ]; then echo "fake-garbage 0.1"; exit 0; fi
echo "hello (world"
echo "unsat???"
