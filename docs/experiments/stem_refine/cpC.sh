P=.venv/bin/python
V='--variant defaults: --variant plane:fruit_depth=canopy-plane'
$P -m applepheno.bench.ab_options runs/tune9001 --backend ncnn --out runs/sr/c9001 $V
$P -m applepheno.bench.ab_options runs/tune_random30 --backend ncnn --out runs/sr/c9201 $V
$P -m applepheno.bench.ab_options runs/landscape_tune/pairs/portrait --backend ncnn --out runs/sr/c16_det_portrait $V
echo DONE
