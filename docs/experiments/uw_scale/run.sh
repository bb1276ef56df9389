#!/bin/bash
cd "$(dirname "$0")/../../.."
A=.venv/bin/applepheno
$A sim pairs --trees 30 --seed 9707 --scale 0.5 --uw-scale 1 --out runs/default30_9707_uw8 --workers 2 > runs/r9707a.log 2>&1
$A sim pairs --trees 30 --seed 9707 --scale 0.5 --out runs/default30_9707 --workers 2 > runs/r9707b.log 2>&1
$A sim pairs --style heldout --trees 30 --seed 9708 --scale 0.5 --uw-scale 1 --out runs/heldout30_9708_uw8 --workers 2 > runs/r9708a.log 2>&1
$A sim pairs --style heldout --trees 30 --seed 9708 --scale 0.5 --out runs/heldout30_9708 --workers 2 > runs/r9708b.log 2>&1
for s in default30_9707_uw8 default30_9707 heldout30_9708_uw8 heldout30_9708; do
  $A measure runs/$s --out runs/m_$s/results.csv --workers 2 > runs/m_$s.log 2>&1
  $A evaluate runs/m_$s/results.csv --truth runs/$s > runs/m_$s.eval 2>&1
  .venv/bin/python -m applepheno.bench.flag_audit runs/m_$s/results.csv --truth runs/$s > runs/m_$s.audit 2>&1
done

