P=.venv/bin/python
$P docs/experiments/stem_refine/second_photo.py --trees 20 --seed 9605 --scale 1.0 --out runs/landscape_9605/pairs/portrait-again
$P -m applepheno.bench.ab_options runs/landscape_9605/pairs/portrait-again --true-boxes --out runs/s9605/o_portrait-again --variant "landscape:"
$P -m applepheno.bench.ab_options runs/landscape_9605/pairs/portrait-again --backend ncnn --out runs/s9605/d_portrait-again --variant "landscape:"
echo DONE
