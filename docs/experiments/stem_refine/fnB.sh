P=.venv/bin/python
V='--variant defaults: --variant k8:fruit_neighbours=8 --variant k16:fruit_neighbours=16'
$P -m applepheno.bench.ab_options runs/tune9001 --true-boxes --out runs/sr/f9001_oracle $V
for h in portrait landscape-left; do
  $P -m applepheno.bench.ab_options runs/landscape_tune64/pairs/$h --true-boxes --out runs/sr/f64_oracle_$h $V
done
echo DONE
