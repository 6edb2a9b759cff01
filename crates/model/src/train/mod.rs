//! Training (paper § Training): InfoNCE over the candidate grid with Adam, on a pool of
//! pre-cropped noisy views, with a run folder that can be resumed exactly.

pub mod candidates;
pub mod loss;
pub mod pool;
pub mod run;
pub mod trainer;

pub use pool::{PoolConfig, PoolSubject, PooledAxes, PooledView, build_pool};
pub use trainer::{TrainConfig, Trainer};
