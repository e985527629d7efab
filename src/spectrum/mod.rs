//! Per-spectrum helpers: signal-to-noise, emission-line and sky masks, the velocity precision
//! limit (CRLB), wavelength helpers.
pub mod crlb;
pub mod lines;
pub mod snr;
