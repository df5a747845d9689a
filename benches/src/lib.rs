//! Support shared by the benchmarks: the machine's measured FMA peak,
//! which the convolution benchmarks print their throughput against.

pub mod peak;
