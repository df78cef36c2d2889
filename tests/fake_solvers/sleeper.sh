#!/bin/sh
# fake solver: answers --version, then never answers (a child process holds the pipes)
if [ "$1" = "--version" ]; then echo "fake-sleeper 0.1"; exit 0; fi
sleep 1000
