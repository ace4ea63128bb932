//! Drills against the real service: `cogctl crash-test` ([`crash`]) kills
//! the server binary mid-stream and checks what survived; `cogctl
//! failover-test` ([`failover`]) kills the writer of two instances on one
//! PostgreSQL database and checks the other took over and nothing was lost
//! or stored twice; `cogctl load` ([`load`]) holds a team's sustained
//! traffic and reports latency. All send the streams of [`workload`].

pub mod crash;
pub mod failover;
pub mod load;
pub mod workload;
