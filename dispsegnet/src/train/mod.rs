//! Training: configuration, the loop, its log and checkpoints.

pub mod checkpoints;
pub mod config;
pub mod curves;
pub mod log;
pub mod replicas;
pub mod resources;
mod run;
pub mod step;

pub use config::{parse_size, DataSource, TrainConfig, WeightConfig};
pub use replicas::{ParallelConfig, Replicas};
pub use run::{open_data, train, Summary};
pub use step::StepOutcome;
