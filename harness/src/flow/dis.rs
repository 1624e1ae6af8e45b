//! DIS optical flow (placeholder module while being written).
