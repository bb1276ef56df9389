P=.venv/bin/python
V='--variant k16:fruit_neighbours=16 --variant k32:fruit_neighbours=32 --variant kall:fruit_neighbours=1000'
$P -m applepheno.bench.ab_options runs/tune9001 --backend ncnn --out runs/sr/F9001 $V
$P -m applepheno.bench.ab_options runs/tune_random30 --backend ncnn --out runs/sr/F9201 $V
$P -m applepheno.bench.ab_options runs/landscape_tune/pairs/portrait --backend ncnn --out runs/sr/F16_det_portrait $V
echo DONE
