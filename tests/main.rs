//! End-to-end tests of the `uavflow` binary.
