# Tuning runs on the sets render.sh makes, detector (ncnn) and true boxes; the arguments are the variants.
#   five probes against one (the former default), and 3 or 7 probes over 40-100 mm:
#     bash tune.sh one:trunk_probes=1 "p3:trunk_probes=3;trunk_span_mm=40" "p5:trunk_probes=5;trunk_span_mm=60" \
#       "p7:trunk_probes=7;trunk_span_mm=60" "p5n:trunk_probes=5;trunk_span_mm=40" "p5w:trunk_probes=5;trunk_span_mm=100"
#   a trunk failing the union check read again at its boxes, against union / 2.18 straight away:
#     bash tune.sh def:trunk_reread=false rr:trunk_reread=true
P=.venv/bin/python
V=(); for v in "$@"; do V+=(--variant "$v"); done
for s in tune_r9201 tune_r9202 tune_r9203 tune_r9211 tune9001_16 tune9001 \
         landscape_tune64/pairs/pairs/portrait landscape_tune64/pairs/pairs/landscape-left \
         landscape_tune64/pairs/pairs/landscape-right; do
  for b in "--backend ncnn" "--true-boxes"; do
    $P -m applepheno.bench.ab_options runs/$s $b --out runs/trunk_probes/tune/$(echo $s$b | tr -c 'a-z0-9' _) "${V[@]}"
  done
done
