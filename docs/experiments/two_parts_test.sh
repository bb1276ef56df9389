# The test sets measured once with today's defaults (variant now:), for a rule that changes flags only: compare
# each results.csv with the same set's under the previous defaults, e.g. runs/trunk_confirm/test/*/now.
P=.venv/bin/python
OUT=runs/two_parts/test
for s in accuracy/pairs_final default30 heldout30_9706 heldout10_64mp; do
  t=$(basename $s)
  $P -m applepheno.bench.ab_options runs/$s --backend ncnn --out $OUT/test_$t --variant now:
  $P -m applepheno.bench.flag_audit $OUT/test_$t/now/results.csv --truth runs/$s
done
$P -m applepheno.bench.ab_options runs/accuracy/pairs_final --true-boxes --out $OUT/test_oracle --variant "now:graft_width=box"
for h in portrait landscape-left landscape-right; do
  for b in "--backend ncnn" "--true-boxes"; do
    $P -m applepheno.bench.ab_options runs/landscape_9605/pairs/$h $b --out $OUT/test_9605_$h$(echo $b | tr -dc a-z | head -c 4) --variant now:
  done
done
