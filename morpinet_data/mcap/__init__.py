"""MCAP container code: the chunked writer and indexed reader, CDR and Foxglove message encodings, and the raw and synced recording contracts."""
