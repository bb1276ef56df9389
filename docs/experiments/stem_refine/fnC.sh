P=.venv/bin/python
V='--variant defaults: --variant k8:fruit_neighbours=8 --variant k16:fruit_neighbours=16'
$P -m applepheno.bench.ab_options runs/tune9001 --backend ncnn --out runs/sr/f9001 $V
$P -m applepheno.bench.ab_options runs/tune_random30 --backend ncnn --out runs/sr/f9201 $V
$P -m applepheno.bench.ab_options runs/landscape_tune/pairs/portrait --backend ncnn --out runs/sr/f16_det_portrait $V
echo DONE
