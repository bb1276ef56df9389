P=.venv/bin/python
V='--variant defaults: --variant centroid:trunk_anchor=centroid --variant centre:trunk_anchor=centre'
for h in portrait landscape-left landscape-right; do
  $P -m applepheno.bench.ab_options runs/landscape_tune64/pairs/$h --backend ncnn --out runs/sr/a64_det_$h $V
done
for h in portrait landscape-left landscape-right; do
  $P -m applepheno.bench.ab_options runs/landscape_tune64/pairs/$h --true-boxes --out runs/sr/a64_oracle_$h $V
done
echo DONE
