set -x
P=.venv/bin/python
for h in portrait landscape-left landscape-right; do
  $P -m applepheno.bench.ab_options runs/landscape_tune64/pairs/$h --true-boxes --out runs/sr/t64_oracle_$h --variant "defaults:" --variant "stem:refine_stem=True"
  $P -m applepheno.bench.ab_options runs/landscape_tune64/pairs/$h --backend ncnn --out runs/sr/t64_det_$h --variant "defaults:" --variant "stem:refine_stem=True"
done
for h in portrait landscape-left landscape-right; do
  $P -m applepheno.bench.ab_options runs/landscape_tune/pairs/$h --backend ncnn --out runs/sr/t16_det_$h --variant "defaults:" --variant "stem:refine_stem=True"
done
$P -m applepheno.bench.ab_options runs/tune9001 --backend ncnn --out runs/sr/t9001 --variant "defaults:" --variant "stem:refine_stem=True"
$P -m applepheno.bench.ab_options runs/tune_random30 --backend ncnn --out runs/sr/t9201 --variant "defaults:" --variant "stem:refine_stem=True"
echo DONE
