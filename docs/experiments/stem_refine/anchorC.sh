P=.venv/bin/python
V='--variant defaults: --variant centroid:trunk_anchor=centroid --variant centre:trunk_anchor=centre'
while pgrep -f "ab_options runs/tune9001" > /dev/null; do sleep 5; done
$P -m applepheno.bench.ab_options runs/tune_random30 --backend ncnn --out runs/sr/a9201 $V
for h in portrait landscape-left landscape-right; do
  $P -m applepheno.bench.ab_options runs/landscape_tune/pairs/$h --backend ncnn --out runs/sr/a16_det_$h $V
done
echo DONE
