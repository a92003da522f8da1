//! Benchmark of one double-DQN update (filled in below).
