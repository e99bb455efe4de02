//! What the tests share.

pub mod onnx_writer;
