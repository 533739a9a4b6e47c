"""One module per `rivetplan` sub-command; each has `register(subparsers)`.

A command converts arguments, calls the core and prints; it computes nothing of its own.
"""
