//! Per-spectrum helpers: signal-to-noise, emission-line and sky masks, wavelength helpers.
