P=.venv/bin/python
V='--variant defaults: --variant gct:graft_check_trunk=True'
for h in portrait landscape-left landscape-right; do
  $P -m applepheno.bench.ab_options runs/landscape_tune64/pairs/$h --backend ncnn --out runs/sr/g64_det_$h $V
  $P -m applepheno.bench.ab_options runs/landscape_tune64/pairs/$h --true-boxes --out runs/sr/g64_oracle_$h $V
done
echo DONE
