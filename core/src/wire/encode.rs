use std::collections::HashMap;

use cograph_proto::v1 as pb;
use prost::Message;

use super::WireError;
use super::quantize::{position_to_cm, quantize_raw, size_to_steps};
use crate::graph::{Edge, Feature, GraphDelta, Node, NodeId};
use crate::vocabulary::LabelVocabulary;

/// Encodes `delta` as protobuf bytes. Labels in `vocabulary` go as indices,
/// others once each as text; coded nodes go in one column block per code
/// length (the shortest in `coded`, the others in `tier_blocks`), dense (raw)
/// nodes in another, each sorted by id.
pub fn encode_delta(
    delta: &GraphDelta,
    vocabulary: &LabelVocabulary,
) -> Result<Vec<u8>, WireError> {
    delta.validate(None, None)?;
    let mut labels = LabelIndexer::new(vocabulary);
    let mut by_width: std::collections::BTreeMap<usize, Vec<&Node>> = Default::default();
    let mut raw: Vec<&Node> = Vec::new();
    for n in &delta.nodes {
        match &n.feature {
            Feature::Code(c) => by_width.entry(c.len()).or_default().push(n),
            Feature::Dense(_) | Feature::Quantized(_) => raw.push(n),
        }
    }
    raw.sort_by_key(|n| n.id);
    let mut blocks = Vec::with_capacity(by_width.len());
    for mut nodes in by_width.into_values() {
        nodes.sort_by_key(|n| n.id);
        blocks.extend(columns(&nodes, &mut labels)?);
    }
    let mut blocks = blocks.into_iter();
    let coded = blocks.next();
    let tier_blocks = blocks.collect();
    let raw = columns(&raw, &mut labels)?;
    let codec = delta.codec.as_ref();
    let msg = pb::GraphDelta {
        robot: delta.robot.to_string(),
        seq: delta.seq,
        codec: codec.map(|c| c.id.clone()).unwrap_or_default(),
        codec_fingerprint: codec.map_or(0, |c| c.fingerprint),
        vocabulary_fingerprint: vocabulary.fingerprint(),
        heading: delta.heading,
        extra_labels: labels.extra,
        coded,
        raw,
        removed_nodes: delta_code_ids({
            let mut ids = delta.removed_nodes.clone();
            ids.sort_unstable();
            ids.dedup();
            ids
        }),
        added_edges: edge_list(&delta.added_edges),
        removed_edges: edge_list(&delta.removed_edges),
        tier_blocks,
        explored_cells: {
            let mut cells = delta.explored.clone();
            cells.sort_unstable();
            cells.dedup();
            cells.into_iter().flatten().collect()
        },
    };
    Ok(msg.encode_to_vec())
}

/// Assigns label indices: vocabulary labels by their index, others after the
/// vocabulary in order of first appearance.
struct LabelIndexer<'a> {
    vocabulary: &'a LabelVocabulary,
    extra: Vec<String>,
    extra_index: HashMap<String, u32>,
}

impl<'a> LabelIndexer<'a> {
    fn new(vocabulary: &'a LabelVocabulary) -> Self {
        Self {
            vocabulary,
            extra: Vec::new(),
            extra_index: HashMap::new(),
        }
    }

    fn index(&mut self, label: &str) -> u32 {
        if let Some(i) = self.vocabulary.index_of(label) {
            return i;
        }
        let next = (self.vocabulary.len() + self.extra.len()) as u32;
        *self.extra_index.entry(label.to_owned()).or_insert_with(|| {
            self.extra.push(label.to_owned());
            next
        })
    }
}

/// Node columns of `nodes` (sorted by id, all coded at one width or all
/// dense); None when empty.
fn columns(
    nodes: &[&Node],
    labels: &mut LabelIndexer,
) -> Result<Option<pb::NodeColumns>, WireError> {
    if nodes.is_empty() {
        return Ok(None);
    }
    let mut c = pb::NodeColumns {
        id_deltas: delta_code_ids(nodes.iter().map(|n| n.id).collect()),
        ..Default::default()
    };
    for n in nodes {
        for x in n.position {
            c.position_cm.push(position_to_cm(n.id, x)?);
        }
        for s in n.size {
            c.size_2cm.push(size_to_steps(n.id, s)?);
        }
        c.label.push(labels.index(&n.label));
        match &n.feature {
            Feature::Code(code) => c.features.extend(code.iter().map(|&b| b as u8)),
            // Still the wire's bytes: sent again as they are.
            Feature::Quantized(q) if q.norm == 1.0 => {
                c.raw_scale.push(q.scale);
                c.features.extend(q.bytes.iter().map(|&b| b as u8));
            }
            Feature::Dense(_) | Feature::Quantized(_) => {
                let f = n.feature.dense().unwrap_or_default();
                let (scale, bytes) = quantize_raw(&f);
                c.raw_scale.push(scale);
                c.features.extend(bytes);
            }
        }
    }
    check_uniform_width(nodes)?;
    Ok(Some(c))
}

/// Every node in a block must have the same feature width, or the decoder
/// could not split the feature bytes.
fn check_uniform_width(nodes: &[&Node]) -> Result<(), WireError> {
    let width = |n: &Node| match &n.feature {
        Feature::Code(c) => c.len(),
        Feature::Dense(f) => f.len(),
        Feature::Quantized(q) => q.bytes.len(),
    };
    let w0 = width(nodes[0]);
    for n in nodes {
        if width(n) != w0 {
            return Err(WireError::ColumnLength {
                column: "features",
                nodes: nodes.len(),
                expected: w0,
                got: width(n),
            });
        }
    }
    Ok(())
}

/// Sorted unique ids → first id, then differences.
fn delta_code_ids(ids: Vec<NodeId>) -> Vec<u32> {
    let mut prev = 0;
    ids.into_iter()
        .map(|id| {
            let d = id - prev;
            prev = id;
            d
        })
        .collect()
}

fn edge_list(edges: &[Edge]) -> Option<pb::EdgeList> {
    if edges.is_empty() {
        return None;
    }
    let mut sorted = edges.to_vec();
    sorted.sort_unstable();
    sorted.dedup();
    let mut prev = 0;
    let mut list = pb::EdgeList::default();
    for e in sorted {
        list.low_deltas.push(e.low() - prev);
        list.spans.push(e.high() - e.low());
        prev = e.low();
    }
    Some(list)
}
