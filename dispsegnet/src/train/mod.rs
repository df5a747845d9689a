//! Training: configuration, the loop, its log and checkpoints.

#[allow(missing_docs)] // not yet documented item by item
pub mod checkpoints;
pub mod config;
#[allow(missing_docs)] // not yet documented item by item
pub mod curves;
pub mod data_folder;
#[allow(missing_docs)] // not yet documented item by item
pub mod log;
pub mod replicas;
#[allow(missing_docs)] // not yet documented item by item
pub mod resources;
pub mod resume_config;
#[allow(missing_docs)] // not yet documented item by item
mod run;
#[cfg(test)]
mod seed_tests;
#[allow(missing_docs)] // not yet documented item by item
pub mod step;

pub use config::{parse_size, DataSource, TrainConfig, WeightConfig};
pub use data_folder::data_root;
pub use replicas::{ParallelConfig, Replicas};
pub use run::{initial_model, open_data, open_split, train, train_with, Progress, Summary};
pub use step::StepOutcome;
