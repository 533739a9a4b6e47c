"""One router per resource: health, robot, analysis, suitability, plans, maps, patterns
(examples, CSV, service info), and web (the page)."""
