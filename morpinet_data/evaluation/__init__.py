"""Evaluation under both protocols, streaming navigation, the report and the results MCAP."""
