# Tuning: one probe (the former default) against 3, 5 and 7 probes over 40-100 mm, detector (ncnn) and true boxes.
P=.venv/bin/python
V='--variant one:trunk_probes=1 --variant p3:trunk_probes=3;trunk_span_mm=40 --variant p5:trunk_probes=5;trunk_span_mm=60
   --variant p7:trunk_probes=7;trunk_span_mm=60 --variant p5n:trunk_probes=5;trunk_span_mm=40
   --variant p5w:trunk_probes=5;trunk_span_mm=100'
for s in tune_r9201 tune_r9202 tune_r9203 tune_r9211 tune9001_16 tune9001 \
         landscape_tune64/pairs/pairs/portrait landscape_tune64/pairs/pairs/landscape-left \
         landscape_tune64/pairs/pairs/landscape-right; do
  for b in "--backend ncnn" "--true-boxes"; do
    $P -m applepheno.bench.ab_options runs/$s $b --out runs/trunk_probes/tune/$(echo $s$b | tr -c 'a-z0-9' _) $V
  done
done
