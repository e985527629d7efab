//! Per-spectrum helpers: signal-to-noise, emission-line and sky masks, wavelength helpers.
pub mod lines;
pub mod snr;
