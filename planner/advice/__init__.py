"""Advice on the work rather than the motion: where to put the panel (`placement`) and what
blow rate keeps clear of the arm's modes (`blow_rate`). Both use the planner's own parts (the
verdicts of planner.suitability, the move-time cost of planner.move_time / planner.ordering)
so that their figures are the ones a plan would report."""
