//! The image operations the extractors, annotators and backends share: sRGB to CIELAB
//! ([`lab`]), Gaussian smoothing of a plane ([`blur`]) and bilinear resampling with
//! half-pixel centres ([`resize`]). Plain functions over row-major planes, no plugin.

pub mod blur;
pub mod lab;
pub mod resize;
