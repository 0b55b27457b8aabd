//! Reading what a user hands xfer, below every format that uses it: files
//! read without trusting them (size caps, regular files only, UTF-8 with the
//! bad byte's position) and the line and column of every value of a YAML
//! file. The spec and the recording format both stand on this.
pub mod file;
pub mod spans;
