P=.venv/bin/python
V='--variant defaults: --variant gct:graft_check_trunk=True'
$P -m applepheno.bench.ab_options runs/tune9001 --backend ncnn --out runs/sr/g9001 $V
$P -m applepheno.bench.ab_options runs/tune_random30 --backend ncnn --out runs/sr/g9201 $V
for h in portrait landscape-left landscape-right; do
  $P -m applepheno.bench.ab_options runs/landscape_tune/pairs/$h --backend ncnn --out runs/sr/g16_det_$h $V
done
$P -m applepheno.bench.ab_options runs/tune9001 --true-boxes --out runs/sr/g9001_oracle $V
echo DONE
