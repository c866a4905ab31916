//! The helper thread of `threads = 2`: `nn::PairWorker` (it lives beside the passes it
//! splits); re-exported here, where CACER-DP's two halves used it first.

pub use nn::PairWorker;
