//! Dataset I/O: MCAP (Foxglove protobuf schemas) and a plain folder format.
//!
//! CONTRACT placeholder: the dataset owner replaces this file.
