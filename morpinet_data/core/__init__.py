"""Building blocks shared by every stage: time bases, frames, numerics, atomic writes, memory, Arrow helpers and the packaged schemas."""
