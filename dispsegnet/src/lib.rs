pub mod data;
pub mod output;
