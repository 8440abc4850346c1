"""Running stages over many recordings: the local and Ray engines and fleet manifests."""
