//! Training: configuration, the loop, its log and checkpoints.

pub mod checkpoints;
pub mod config;
pub mod curves;
pub mod data_folder;
pub mod log;
pub mod replicas;
pub mod resources;
pub mod resume_config;
mod run;
#[cfg(test)]
mod seed_tests;
pub mod step;

pub use config::{parse_size, DataSource, TrainConfig, WeightConfig};
pub use data_folder::data_root;
pub use replicas::{ParallelConfig, Replicas};
pub use run::{initial_model, open_data, open_split, train, train_with, Progress, Summary};
pub use step::StepOutcome;
