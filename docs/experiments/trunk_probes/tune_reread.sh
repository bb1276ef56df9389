# Tuning: a trunk that fails the check against the union, read again at its lowest boxes (trunk_reread), against
# union / 2.18 straight away; the five-probe trunk in both. Detector (ncnn) and true boxes; tune.sh's sets.
P=.venv/bin/python
V='--variant def:trunk_reread=false --variant rr:trunk_reread=true'
for s in tune_r9201 tune_r9202 tune_r9203 tune_r9211 tune9001_16 tune9001 \
         landscape_tune64/pairs/pairs/portrait landscape_tune64/pairs/pairs/landscape-left \
         landscape_tune64/pairs/pairs/landscape-right; do
  for b in "--backend ncnn" "--true-boxes"; do
    $P -m applepheno.bench.ab_options runs/$s $b --out runs/trunk_reread/tune/$(echo $s$b | tr -c 'a-z0-9' _) $V
  done
done
