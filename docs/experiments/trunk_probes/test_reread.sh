# The test sets, scored once more for the trunk read again at its boxes (trunk_reread), chosen on tune_reread.sh.
P=.venv/bin/python
V='--variant before:trunk_reread=false --variant now:'
for s in accuracy/pairs_final default30 heldout30_9706 heldout10_64mp; do
  t=$(basename $s)
  $P -m applepheno.bench.ab_options runs/$s --backend ncnn --out runs/trunk_reread/test_$t $V
  for v in before now; do $P -m applepheno.bench.flag_audit runs/trunk_reread/test_$t/$v/results.csv --truth runs/$s; done
done
$P -m applepheno.bench.ab_options runs/accuracy/pairs_final --true-boxes --out runs/trunk_reread/test_oracle \
  --variant "before:graft_width=box;trunk_reread=false" --variant "now:graft_width=box"
for h in portrait landscape-left landscape-right; do
  for b in "--backend ncnn" "--true-boxes"; do
    $P -m applepheno.bench.ab_options runs/landscape_9605/pairs/$h $b --out runs/trunk_reread/test_9605_$h$(echo $b | tr -dc a-z | head -c 4) $V
  done
done
