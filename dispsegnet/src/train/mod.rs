//! Training: configuration, the loop, its log and checkpoints.

pub mod checkpoints;
pub mod config;
pub mod log;
pub mod resources;
mod run;

pub use config::{parse_size, DataSource, TrainConfig, WeightConfig};
pub use run::{open_data, train, Summary};
