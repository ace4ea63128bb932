//! Drills against the real service: `cogctl crash-test` ([`crash`]) kills
//! the server binary mid-stream and checks what survived; `cogctl load`
//! ([`load`]) holds a team's sustained traffic and reports latency. Both
//! send the streams of [`workload`].

pub mod crash;
pub mod load;
pub mod workload;
