"""Benchmark runners behind `cfmpfc bench ...` and `cfmpfc profile ...`.

They sit at the top of the house beside the CLI (they drive sim, control and solvers
together), so each runner is a plain function returning a JSON-able dict; the CLI only
parses arguments, prints the table and writes `--json`.
"""
