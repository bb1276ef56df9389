"""Measure: depths and boxes to the five phenotypes, edge refinement, tree top, posture, results, evaluation."""
