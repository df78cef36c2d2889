#!/bin/sh
# fake solver (control): answers unsat to every (check-sat) of the file, exits 0
if [ "$1" = "--version" ]; then echo "fake-unsat 0.1"; exit 0; fi
n=$(grep -c "(check-sat)" "$(eval echo \${$#})")
i=0
while [ "$i" -lt "$n" ]; do echo unsat; i=$((i+1)); done
