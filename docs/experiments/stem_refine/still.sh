P=.venv/bin/python
for h in portrait left; do
  $P docs/experiments/stem_refine/second_photo.py --trees 10 --seed 9605 --hold $h --still --noise-shift 0 --out runs/landscape_9605/pairs/still-$h
done
for h in portrait left; do
  $P -m applepheno.bench.ab_options runs/landscape_9605/pairs/still-$h --true-boxes --out runs/s9605/o_still-$h --variant "landscape:"
done
echo DONE
# with 16 fruit neighbours (the default since): the same two measurements, into runs/s9605/o16_still-{portrait,left}
#   .venv/bin/python -m applepheno.bench.ab_options runs/landscape_9605/pairs/still-$h --true-boxes --out runs/s9605/o16_still-$h --variant "landscape:"
