#!/bin/sh
# fake solver: answers unsat to everything, then dies with a non-zero exit code
if [ "$1" = "--version" ]; then echo "fake-crash 0.1"; exit 0; fi
n=$(grep -c "(check-sat)" "$(eval echo \${$#})")
i=0
while [ "$i" -lt "$n" ]; do echo unsat; i=$((i+1)); done
exit 3
