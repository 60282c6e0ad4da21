"""`python -m smarla_logs ...`: the `smarla` command."""

from .cli import main

main()
