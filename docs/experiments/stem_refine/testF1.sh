P=.venv/bin/python
V='--variant before:fruit_neighbours=4 --variant defaults:'
$P -m applepheno.bench.ab_options runs/accuracy/pairs_final --backend ncnn --out runs/sr/T9101 $V
$P -m applepheno.bench.ab_options runs/accuracy/pairs_final --true-boxes --out runs/sr/T9101_oracle $V
$P -m applepheno.bench.ab_options runs/default30 --backend ncnn --out runs/sr/T9702 $V
echo DONE
