#!/bin/sh
# fake solver: answers sat with a model that is not a counterexample
if [ "$1" = "--version" ]; then echo "fake-bogus-sat 0.1"; exit 0; fi
echo "sat"
echo "((define-fun x1 () Real 0.5) (define-fun x2 () Real (- 0.25)))"
