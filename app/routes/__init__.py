"""One router per resource: health, robot, analysis, suitability, plans, maps."""
