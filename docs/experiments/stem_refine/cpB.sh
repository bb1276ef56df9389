P=.venv/bin/python
V='--variant defaults: --variant plane:fruit_depth=canopy-plane'
$P -m applepheno.bench.ab_options runs/tune9001 --true-boxes --out runs/sr/c9001_oracle $V
for h in portrait landscape-left; do
  $P -m applepheno.bench.ab_options runs/landscape_tune64/pairs/$h --true-boxes --out runs/sr/c64_oracle_$h $V
done
echo DONE
