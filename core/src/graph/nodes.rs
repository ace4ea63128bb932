//! [`Nodes`]: a graph's nodes by id, each in a box of its own.
//!
//! A robot's ids mostly come in ascending order, and std's B-tree splits a
//! full leaf so that such inserts leave every leaf about half full (6 of
//! 11 entries). A half-empty leaf of 8-byte boxes wastes a tenth of what one
//! of 80-byte nodes does. The global map boxes its nodes for the same
//! reason; with both, a 1e6-node map's RSS fell by about a tenth (README,
//! *At scale*).

use std::collections::BTreeMap;
use std::collections::btree_map;

use super::{Node, NodeId};

/// Nodes by id, in id order.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Nodes(BTreeMap<NodeId, Box<Node>>);

impl Nodes {
    /// Number of nodes.
    pub fn len(&self) -> usize {
        self.0.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// Node `id`.
    pub fn get(&self, id: &NodeId) -> Option<&Node> {
        self.0.get(id).map(|n| &**n)
    }

    /// Whether node `id` is there.
    pub fn contains_key(&self, id: &NodeId) -> bool {
        self.0.contains_key(id)
    }

    /// The ids, ascending.
    pub fn keys(&self) -> btree_map::Keys<'_, NodeId, Box<Node>> {
        self.0.keys()
    }

    /// The nodes by ascending id.
    pub fn values(&self) -> impl DoubleEndedIterator<Item = &Node> + ExactSizeIterator + Clone {
        self.0.values().map(|n| &**n)
    }

    /// Puts `node` under its id, replacing the node there (in its box).
    pub(crate) fn insert(&mut self, node: &Node) {
        match self.0.entry(node.id) {
            btree_map::Entry::Occupied(mut e) => **e.get_mut() = node.clone(),
            btree_map::Entry::Vacant(e) => {
                e.insert(Box::new(node.clone()));
            }
        }
    }

    /// Takes node `id` out.
    pub(crate) fn remove(&mut self, id: &NodeId) -> Option<Node> {
        self.0.remove(id).map(|n| *n)
    }
}

impl std::ops::Index<&NodeId> for Nodes {
    type Output = Node;

    /// Node `id`; panics when it is not there, as a map's index does.
    fn index(&self, id: &NodeId) -> &Node {
        &self.0[id]
    }
}

impl FromIterator<(NodeId, Node)> for Nodes {
    fn from_iter<I: IntoIterator<Item = (NodeId, Node)>>(iter: I) -> Self {
        Self(iter.into_iter().map(|(id, n)| (id, Box::new(n))).collect())
    }
}
