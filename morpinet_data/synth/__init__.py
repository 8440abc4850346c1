"""Writers of test and benchmark inputs: simulated RTK logs and fleets of recordings derived from the public data."""
