//! Model implementations of our own, where candle-transformers' cannot be used as is.

pub mod qwen3_vl;
