//! [`Robots`]: the team map's robot states, each stamped with an edit
//! number whenever it can have changed, so that a save can leave out a
//! robot saved before and unchanged since (`snapshot.rs`).
//!
//! Every way to a robot's state for writing goes through here and takes a
//! new stamp; reading goes through `Deref`. So a robot with the stamp it had
//! when it was saved is, byte for byte, the robot saved.

use std::collections::BTreeMap;
use std::ops::Deref;
use std::sync::OnceLock;
use std::sync::atomic::{AtomicU64, Ordering};

use super::RobotState;
use crate::graph::RobotName;

// Stamps are never handed out twice, in this process or (from a random
// start) in any other one whose stamps a database may hold.
fn next_edit() -> u64 {
    static NEXT: OnceLock<AtomicU64> = OnceLock::new();
    NEXT.get_or_init(|| AtomicU64::new(rand::random::<u64>() >> 1))
        .fetch_add(1, Ordering::Relaxed)
}

/// The robots' states by name.
#[derive(Clone, Debug, Default)]
pub(super) struct Robots(BTreeMap<RobotName, RobotState>);

impl Deref for Robots {
    type Target = BTreeMap<RobotName, RobotState>;

    fn deref(&self) -> &Self::Target {
        &self.0
    }
}

impl Robots {
    /// Robots loaded from a save, each with a new stamp.
    pub(super) fn loaded(mut robots: BTreeMap<RobotName, RobotState>) -> Self {
        for s in robots.values_mut() {
            s.edit = next_edit();
        }
        Self(robots)
    }

    /// `robot`'s state to change.
    pub(super) fn get_mut(&mut self, robot: &RobotName) -> Option<&mut RobotState> {
        let s = self.0.get_mut(robot)?;
        s.edit = next_edit();
        Some(s)
    }

    /// `robot`'s state to change, made by `new` if it has none.
    pub(super) fn get_or_insert_with(
        &mut self,
        robot: &RobotName,
        new: impl FnOnce() -> RobotState,
    ) -> &mut RobotState {
        let s = self.0.entry(robot.clone()).or_insert_with(new);
        s.edit = next_edit();
        s
    }

    /// Every robot's state to change.
    pub(super) fn values_mut(&mut self) -> impl Iterator<Item = &mut RobotState> {
        for s in self.0.values_mut() {
            s.edit = next_edit();
        }
        self.0.values_mut()
    }
}
