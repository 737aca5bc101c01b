#!/bin/bash
# usage: docs/results/paper_avoid/levers/diag.sh NAME SCENARIO ITER [--set ...]   (train fomaml, evaluate on 40 tasks)
# run from the repository root with the package's environment active
export OMP_NUM_THREADS=1
name=$1; scn=$2; it=$3; shift 3
out=runs/diag/$name
rm -rf $out
t0=$(date +%s)
nice -n 10 uavswarm train $scn --algo fomaml --iterations $it --set train.validate_every=100000 "$@" --out $out/fomaml --quiet > $out.train.log 2>&1
t1=$(date +%s)
nice -n 10 uavswarm evaluate $out/fomaml/checkpoint.pt --tasks 40 --out $out/eval --quiet "$@" > $out.eval.log 2>&1
t2=$(date +%s)
echo "$name train $((t1-t0)) s eval $((t2-t1)) s" >> $out.eval.log
