P=.venv/bin/python
V='--variant before:fruit_neighbours=4 --variant defaults:'
$P -m applepheno.bench.ab_options runs/heldout30_9706 --backend ncnn --out runs/sr/T9706 $V
for h in portrait landscape-left landscape-right; do
  $P -m applepheno.bench.ab_options runs/landscape_9605/pairs/$h --backend ncnn --out runs/sr/T9605d_$h $V
  $P -m applepheno.bench.ab_options runs/landscape_9605/pairs/$h --true-boxes --out runs/sr/T9605o_$h $V
done
echo DONE
