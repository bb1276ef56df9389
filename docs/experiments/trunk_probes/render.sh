# The pairs of the trunk-probe study (2-core AMD EPYC, about 6 minutes in all). Tuning: random look 9201-9203,
# 9211 and the default look 9001 at 16 MP, 9001 at 64 MP, the landscape bench's 10 tuning scenes (9604).
# Test, scored once: 9101 (64 MP), 9702 (16 MP), held-out 9706 (16 MP) and 9703 (64 MP), 9605 landscape scenes.
P=.venv/bin/python
for s in 9201 9202 9203 9211; do $P -m applepheno sim pairs --style random --seed $s --trees 30 --scale 0.5 --out runs/tune_r$s; done
$P -m applepheno sim pairs --seed 9001 --trees 30 --scale 0.5 --out runs/tune9001_16
$P -m applepheno sim pairs --seed 9001 --trees 30 --scale 1.0 --out runs/tune9001
$P -c "from pathlib import Path; from applepheno.bench.landscape import render; render(Path('runs/landscape_tune64/pairs'), 10, 9604, 1.0)"
$P -m applepheno sim pairs --seed 9101 --trees 30 --out runs/accuracy/pairs_final
$P -m applepheno sim pairs --seed 9702 --trees 30 --scale 0.5 --out runs/default30
$P -m applepheno sim pairs --style heldout --seed 9706 --trees 30 --scale 0.5 --out runs/heldout30_9706
$P -m applepheno sim pairs --style heldout --seed 9703 --trees 10 --out runs/heldout10_64mp
$P -c "from pathlib import Path; from applepheno.bench.landscape import render; render(Path('runs/landscape_9605'), 20, 9605, 1.0)"
