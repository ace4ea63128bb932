//! [`Robots`]: the team map's robot states, each stamped with an edit
//! number whenever it can have changed, so that a save can leave out a
//! robot saved before and unchanged since (`snapshot.rs`).
//!
//! Every way to a robot's state for writing goes through here and takes a
//! new stamp; reading goes through `Deref`. So a robot with the stamp it had
//! when it was saved is, byte for byte, the robot saved.

use std::collections::BTreeMap;
use std::ops::Deref;

use super::RobotState;
use crate::graph::RobotName;
use crate::merge::edit_stamp::next_edit;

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
