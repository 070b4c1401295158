//! odoless wiring library.
