"""Pipelines, windowed Parquet training sets, their dataset cards, the make plan and the synced-MCAP hand-off."""
