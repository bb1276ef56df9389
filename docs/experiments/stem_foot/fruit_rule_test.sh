# The test sets measured once with the fruit-behind-the-stem rule (today's defaults), each compared with the
# same set measured before it (runs/match_blur/test/*/before: the defaults without the rule).
P=.venv/bin/python
OUT=runs/fruit_rule/test
B=runs/match_blur/test
run() {  # name pairs [ab_options args]
  local name=$1 pairs=$2; shift 2
  $P -m applepheno.bench.ab_options $pairs "$@" --out $OUT/$name --variant now:
  $P docs/experiments/stem_foot/compare_flags.py $B/$name/before/results.csv $OUT/$name/now/results.csv $pairs
}
run test_pairs_final runs/accuracy/pairs_final --backend ncnn
run test_default30 runs/default30 --backend ncnn
run test_heldout30_9706 runs/heldout30_9706 --backend ncnn
run test_heldout10_64mp runs/heldout10_64mp --backend ncnn
run test_heldout30_9710 runs/heldout30_9710 --backend ncnn
run test_heldout30_9709 runs/heldout30_9709 --backend ncnn
for h in portrait landscape-left landscape-right; do
  run test_9605_${h}back runs/landscape_9605/pairs/$h --backend ncnn
  run test_9605_${h}true runs/landscape_9605/pairs/$h --true-boxes
done
