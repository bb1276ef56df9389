# The test sets scored once: the defaults (before:, no template blur) against the templates blurred like the
# ultra-wide (now:), with each set's flag audit. When this ran the blur was briefly the default, so the
# recorded runs name the variants "before:match_upsample_blur=False" and "now:"; the figures are the same.
# 9710 is a held-out set rendered fresh for this comparison
# (sim pairs --style heldout --seed 9710 --trees 30 --scale 0.5 --out runs/heldout30_9710).
P=.venv/bin/python
OUT=${OUT:-runs/match_blur/test}
bash docs/experiments/trunk_probes/test.sh "" "$OUT" "match_upsample_blur=True"
for s in heldout30_9710 heldout30_9709; do
  $P -m applepheno.bench.ab_options runs/$s --backend ncnn --out $OUT/test_$s \
    --variant before: --variant now:match_upsample_blur=True
  for v in before now; do $P -m applepheno.bench.flag_audit $OUT/test_$s/$v/results.csv --truth runs/$s; done
done
