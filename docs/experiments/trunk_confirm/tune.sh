# Tuning runs for the confirmed trunk (a trunk failing the union check kept where its two readings agree):
# the pairs of docs/experiments/trunk_probes/render.sh (runs/tune_random30 is the random look's seed 9201),
# detector (ncnn) and true boxes; the arguments are the variants, e.g.
#   bash tune.sh def: c05:trunk_confirm_tol=0.05 c10:trunk_confirm_tol=0.10 c15:trunk_confirm_tol=0.15
P=.venv/bin/python
OUT=${OUT:-runs/trunk_confirm/tune}
V=(); for v in "$@"; do V+=(--variant "$v"); done
for s in tune_random30 tune_r9202 tune_r9203 tune_r9211 tune9001_16 tune9001 \
         landscape_tune64/pairs/pairs/portrait landscape_tune64/pairs/pairs/landscape-left \
         landscape_tune64/pairs/pairs/landscape-right; do
  for b in "--backend ncnn" "--true-boxes"; do
    $P -m applepheno.bench.ab_options runs/$s $b --out $OUT/$(echo $s$b | tr -c 'a-z0-9' _) "${V[@]}"
  done
done
