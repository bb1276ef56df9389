# The fruit-depth tuning runs: six tuning sets, half per PART so that two can run side by side.
#   V='--variant defaults: --variant k8:fruit_neighbours=8 --variant k16:fruit_neighbours=16' TAG=f PART=B bash tune_fruit.sh
# Runs as made: k 4/8/16 (TAG=f), k 16/32/all (TAG=F, V with k16, k32:fruit_neighbours=32, kall:fruit_neighbours=1000),
# the canopy plane (TAG=c, V='--variant defaults: --variant plane:fruit_depth=canopy-plane', with its patch applied),
# the canopy's depth window (TAG=h, canopy_halfdepth_mm 400 and 1200 against 800).
P=.venv/bin/python
if [ "$PART" = B ]; then
  $P -m applepheno.bench.ab_options runs/tune9001 --true-boxes --out runs/sr/${TAG}9001_oracle $V
  for h in portrait landscape-left; do
    $P -m applepheno.bench.ab_options runs/landscape_tune64/pairs/$h --true-boxes --out runs/sr/${TAG}64_oracle_$h $V
  done
else
  $P -m applepheno.bench.ab_options runs/tune9001 --backend ncnn --out runs/sr/${TAG}9001 $V
  $P -m applepheno.bench.ab_options runs/tune_random30 --backend ncnn --out runs/sr/${TAG}9201 $V
  $P -m applepheno.bench.ab_options runs/landscape_tune/pairs/portrait --backend ncnn --out runs/sr/${TAG}16_det_portrait $V
fi
