# The test sets, scored once with a rule chosen on tune.sh's sets, against the settings it replaced; the flag
# audit of each. BEFORE: those settings; OUT: where the runs go; AFTER (optional): the rule's settings where
# it is not the default.
#   bash test.sh "trunk_probes=1" runs/trunk_probes        (five probes against one)
#   bash test.sh "trunk_reread=false" runs/trunk_reread    (the trunk read again at its boxes against not)
BEFORE=$1 OUT=$2 AFTER=$3
P=.venv/bin/python
V="--variant before:$BEFORE --variant now:$AFTER"
for s in accuracy/pairs_final default30 heldout30_9706 heldout10_64mp; do
  t=$(basename $s)
  $P -m applepheno.bench.ab_options runs/$s --backend ncnn --out $OUT/test_$t $V
  for v in before now; do $P -m applepheno.bench.flag_audit $OUT/test_$t/$v/results.csv --truth runs/$s; done
done
$P -m applepheno.bench.ab_options runs/accuracy/pairs_final --true-boxes --out $OUT/test_oracle \
  --variant "before:graft_width=box;$BEFORE" --variant "now:graft_width=box;$AFTER"
for h in portrait landscape-left landscape-right; do
  for b in "--backend ncnn" "--true-boxes"; do
    $P -m applepheno.bench.ab_options runs/landscape_9605/pairs/$h $b --out $OUT/test_9605_$h$(echo $b | tr -dc a-z | head -c 4) $V
  done
done
