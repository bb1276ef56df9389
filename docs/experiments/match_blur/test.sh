# The test sets scored once: the defaults (before:, no template blur) against the templates blurred like the
# ultra-wide (now:), with each set's flag audit. When this ran the blur was briefly the default, so the
# recorded runs name the variants "before:match_upsample_blur=False" and "now:"; the figures are the same.
# 9710 is a held-out set rendered fresh for this comparison
# (sim pairs --style heldout --seed 9710 --trees 30 --scale 0.5 --out runs/heldout30_9710).
P=.venv/bin/python
OUT=${OUT:-runs/match_blur/test}
V="--variant before: --variant now:match_upsample_blur=True"
for s in accuracy/pairs_final default30 heldout30_9706 heldout10_64mp heldout30_9710 heldout30_9709; do
  t=$(basename $s)
  $P -m applepheno.bench.ab_options runs/$s --backend ncnn --out $OUT/test_$t $V
  for v in before now; do $P -m applepheno.bench.flag_audit $OUT/test_$t/$v/results.csv --truth runs/$s; done
done
$P -m applepheno.bench.ab_options runs/accuracy/pairs_final --true-boxes --out $OUT/test_oracle \
  --variant "before:graft_width=box" --variant "now:graft_width=box;match_upsample_blur=True"
for h in portrait landscape-left landscape-right; do
  for b in "--backend ncnn" "--true-boxes"; do
    $P -m applepheno.bench.ab_options runs/landscape_9605/pairs/$h $b --out $OUT/test_9605_$h$(echo $b | tr -dc a-z | head -c 4) $V
  done
done
