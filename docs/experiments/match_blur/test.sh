# The test sets scored once with the templates blurred like the ultra-wide (now:, the default) against
# before (match_upsample_blur=False), with each set's flag audit; 9710 is a held-out set rendered fresh for
# this comparison (sim pairs --style heldout --seed 9710 --trees 30 --scale 0.5 --out runs/heldout30_9710).
OUT=${OUT:-runs/match_blur/test}
bash docs/experiments/trunk_probes/test.sh "match_upsample_blur=False" "$OUT"
P=.venv/bin/python
for s in heldout30_9710 heldout30_9709; do
  $P -m applepheno.bench.ab_options runs/$s --backend ncnn --out $OUT/test_$s \
    --variant before:match_upsample_blur=False --variant now:
  for v in before now; do $P -m applepheno.bench.flag_audit $OUT/test_$s/$v/results.csv --truth runs/$s; done
done
