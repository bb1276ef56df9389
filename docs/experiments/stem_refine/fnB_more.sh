P=.venv/bin/python
V='--variant k16:fruit_neighbours=16 --variant k32:fruit_neighbours=32 --variant kall:fruit_neighbours=1000'
$P -m applepheno.bench.ab_options runs/tune9001 --true-boxes --out runs/sr/F9001_oracle $V
for h in portrait landscape-left; do
  $P -m applepheno.bench.ab_options runs/landscape_tune64/pairs/$h --true-boxes --out runs/sr/F64_oracle_$h $V
done
echo DONE
