use cograph_proto::v1 as pb;
use prost::Message;

use super::WireError;
use super::quantize::{cm_to_position, steps_to_size};
use crate::graph::{
    CodecTag, Edge, Feature, GraphDelta, Node, NodeId, QuantizedFeature, RobotName,
};
use crate::vocabulary::LabelVocabulary;

/// Bounds on what one delta may hold, checked before anything is allocated
/// per node.
#[derive(Clone, Debug)]
pub struct DecodeLimits {
    /// Nodes (coded + raw) per delta.
    pub max_nodes: usize,
    /// Edges added plus removed per delta.
    pub max_edges: usize,
    /// Labels outside the vocabulary per delta.
    pub max_extra_labels: usize,
    /// Explored cells per delta.
    pub max_explored: usize,
}

impl Default for DecodeLimits {
    fn default() -> Self {
        Self {
            max_nodes: 100_000,
            max_edges: 1_000_000,
            max_extra_labels: 10_000,
            max_explored: 1_000_000,
        }
    }
}

/// Decodes protobuf bytes into a delta, checking every column against the
/// node count, the vocabulary fingerprint, and every value (see
/// [`GraphDelta::validate`]). Codes stay codes: decoding them needs the codec
/// the delta names. Raw features come back dequantized.
pub fn decode_delta(
    bytes: &[u8],
    vocabulary: &LabelVocabulary,
    limits: &DecodeLimits,
) -> Result<GraphDelta, WireError> {
    let msg = pb::GraphDelta::decode(bytes)?;
    if msg.vocabulary_fingerprint != vocabulary.fingerprint() {
        return Err(WireError::VocabularyMismatch {
            expected: vocabulary.fingerprint(),
            got: msg.vocabulary_fingerprint,
        });
    }
    check_limit("tier_blocks", msg.tier_blocks.len(), MAX_TIER_BLOCKS)?;
    let n_coded = msg.coded.as_ref().map_or(0, |c| c.id_deltas.len())
        + msg
            .tier_blocks
            .iter()
            .map(|c| c.id_deltas.len())
            .sum::<usize>();
    let n_raw = msg.raw.as_ref().map_or(0, |c| c.id_deltas.len());
    check_limit("nodes", n_coded + n_raw, limits.max_nodes)?;
    check_limit(
        "extra_labels",
        msg.extra_labels.len(),
        limits.max_extra_labels,
    )?;
    let n_edges = [&msg.added_edges, &msg.removed_edges]
        .iter()
        .map(|e| e.as_ref().map_or(0, |e| e.low_deltas.len()))
        .sum();
    check_limit("edges", n_edges, limits.max_edges)?;
    check_limit(
        "explored_cells",
        msg.explored_cells.len() / 2,
        limits.max_explored,
    )?;
    if msg.explored_cells.len() % 2 != 0 {
        return Err(WireError::ColumnLength {
            column: "explored_cells",
            got: msg.explored_cells.len(),
            nodes: 0,
            expected: msg.explored_cells.len() + 1,
        });
    }
    for l in &msg.extra_labels {
        if l.len() > crate::graph::MAX_LABEL_BYTES {
            return Err(WireError::TooLarge {
                what: "extra_labels[].len",
                got: l.len(),
                limit: crate::graph::MAX_LABEL_BYTES,
            });
        }
    }

    let labels = Labels {
        vocabulary,
        extra: &msg.extra_labels,
    };
    let mut nodes = Vec::with_capacity(n_coded + n_raw);
    read_coded_blocks(&msg, &labels, &mut nodes)?;
    if let Some(c) = &msg.raw {
        read_columns(c, Block::Raw, &labels, &mut nodes)?;
    }
    let delta = GraphDelta {
        robot: RobotName::new(msg.robot)?,
        seq: msg.seq,
        codec: (!msg.codec.is_empty()).then_some(CodecTag {
            id: msg.codec,
            fingerprint: msg.codec_fingerprint,
        }),
        heading: msg.heading,
        nodes,
        removed_nodes: undelta_ids(&msg.removed_nodes, "removed_nodes")?,
        added_edges: read_edges(msg.added_edges.as_ref(), "added_edges")?,
        removed_edges: read_edges(msg.removed_edges.as_ref(), "removed_edges")?,
        explored: msg
            .explored_cells
            .chunks_exact(2)
            .map(|c| [c[0], c[1]])
            .collect(),
    };
    delta.validate(None, None)?;
    Ok(delta)
}

/// Reads `coded`, then each tier block, whose code lengths must grow: a
/// block's length names its tier of the ladder `msg.codec`.
fn read_coded_blocks(
    msg: &pb::GraphDelta,
    labels: &Labels,
    nodes: &mut Vec<Node>,
) -> Result<(), WireError> {
    if msg.coded.is_none() && !msg.tier_blocks.is_empty() {
        return Err(WireError::MissingCodedBlock);
    }
    let coded = msg.coded.iter().map(|c| (c, Block::Coded));
    let tiers = msg.tier_blocks.iter().map(|c| (c, Block::Tier));
    let mut previous = 0;
    for (c, block) in coded.chain(tiers) {
        if msg.codec.is_empty() {
            return Err(WireError::MissingCodec);
        }
        let before = nodes.len();
        read_columns(c, block, labels, nodes)?;
        let width = match nodes[before..].first().map(|n| &n.feature) {
            Some(Feature::Code(code)) => code.len(),
            _ => 0,
        };
        if block == Block::Tier && width <= previous {
            return Err(WireError::TierBlockOrder {
                previous,
                got: width,
            });
        }
        previous = width;
    }
    Ok(())
}

/// Most tier blocks a delta may carry: more than any ladder has tiers.
const MAX_TIER_BLOCKS: usize = 15;

fn check_limit(what: &'static str, got: usize, limit: usize) -> Result<(), WireError> {
    if got > limit {
        return Err(WireError::TooLarge { what, got, limit });
    }
    Ok(())
}

#[derive(Clone, Copy, PartialEq)]
enum Block {
    Coded,
    Tier,
    Raw,
}

impl Block {
    fn column(self, name: &'static str) -> &'static str {
        // Static names keep errors allocation-free.
        match (self, name) {
            (Block::Coded, "ids") => "coded.id_deltas",
            (Block::Coded, "position") => "coded.position_cm",
            (Block::Coded, "size") => "coded.size_2cm",
            (Block::Coded, "label") => "coded.label",
            (Block::Coded, "scale") => "coded.raw_scale",
            (Block::Coded, _) => "coded.features",
            (Block::Tier, "ids") => "tier_blocks[].id_deltas",
            (Block::Tier, "position") => "tier_blocks[].position_cm",
            (Block::Tier, "size") => "tier_blocks[].size_2cm",
            (Block::Tier, "label") => "tier_blocks[].label",
            (Block::Tier, "scale") => "tier_blocks[].raw_scale",
            (Block::Tier, _) => "tier_blocks[].features",
            (Block::Raw, "ids") => "raw.id_deltas",
            (Block::Raw, "position") => "raw.position_cm",
            (Block::Raw, "size") => "raw.size_2cm",
            (Block::Raw, "label") => "raw.label",
            (Block::Raw, "scale") => "raw.raw_scale",
            (Block::Raw, _) => "raw.features",
        }
    }
}

struct Labels<'a> {
    vocabulary: &'a LabelVocabulary,
    extra: &'a [String],
}

impl Labels<'_> {
    fn name(&self, node: NodeId, index: u32) -> Result<String, WireError> {
        let v = self.vocabulary.len();
        let found = match (index as usize).checked_sub(v) {
            None => self.vocabulary.name(index),
            Some(i) => self.extra.get(i).map(String::as_str),
        };
        found
            .map(str::to_owned)
            .ok_or(WireError::LabelIndex { node, index })
    }
}

fn expect_len(
    column: &'static str,
    nodes: usize,
    expected: usize,
    got: usize,
) -> Result<(), WireError> {
    if expected != got {
        return Err(WireError::ColumnLength {
            column,
            nodes,
            expected,
            got,
        });
    }
    Ok(())
}

fn read_columns(
    c: &pb::NodeColumns,
    block: Block,
    labels: &Labels,
    out: &mut Vec<Node>,
) -> Result<(), WireError> {
    let ids = undelta_ids(&c.id_deltas, block.column("ids"))?;
    let n = ids.len();
    expect_len(block.column("position"), n, 3 * n, c.position_cm.len())?;
    expect_len(block.column("size"), n, 3 * n, c.size_2cm.len())?;
    expect_len(block.column("label"), n, n, c.label.len())?;
    let scales = if block == Block::Raw { n } else { 0 };
    expect_len(block.column("scale"), n, scales, c.raw_scale.len())?;
    // The feature width is whatever evenly splits the bytes; the codec or the
    // team's dimension checks it later.
    let width = c.features.len().checked_div(n).unwrap_or(0);
    if n > 0 && (width == 0 || width * n != c.features.len()) {
        return Err(WireError::ColumnLength {
            column: block.column("features"),
            nodes: n,
            expected: n * width.max(1),
            got: c.features.len(),
        });
    }
    for (i, id) in ids.into_iter().enumerate() {
        let p = &c.position_cm[3 * i..3 * i + 3];
        let s = &c.size_2cm[3 * i..3 * i + 3];
        let bytes = &c.features[width * i..width * (i + 1)];
        let feature = match block {
            Block::Coded | Block::Tier => Feature::Code(bytes.iter().map(|&b| b as i8).collect()),
            Block::Raw => Feature::Quantized(QuantizedFeature::from_wire(
                c.raw_scale[i],
                bytes.iter().map(|&b| b as i8).collect(),
            )),
        };
        out.push(Node {
            id,
            position: [
                cm_to_position(p[0]),
                cm_to_position(p[1]),
                cm_to_position(p[2]),
            ],
            size: [
                steps_to_size(s[0]),
                steps_to_size(s[1]),
                steps_to_size(s[2]),
            ],
            label: labels.name(id, c.label[i])?,
            feature,
        });
    }
    Ok(())
}

/// First id, then differences → ids; a difference of 0 after the first repeats an id.
fn undelta_ids(deltas: &[u32], column: &'static str) -> Result<Vec<NodeId>, WireError> {
    let mut ids = Vec::with_capacity(deltas.len());
    let mut acc: u32 = 0;
    for (i, &d) in deltas.iter().enumerate() {
        if i > 0 && d == 0 {
            return Err(WireError::RepeatedId { column, id: acc });
        }
        acc = acc.checked_add(d).ok_or(WireError::IdOverflow(column))?;
        ids.push(acc);
    }
    Ok(ids)
}

fn read_edges(list: Option<&pb::EdgeList>, column: &'static str) -> Result<Vec<Edge>, WireError> {
    let Some(list) = list else {
        return Ok(Vec::new());
    };
    let n = list.low_deltas.len();
    expect_len(column, n, n, list.spans.len())?;
    let mut low: u32 = 0;
    let mut edges = Vec::with_capacity(n);
    for (&d, &span) in list.low_deltas.iter().zip(&list.spans) {
        low = low.checked_add(d).ok_or(WireError::IdOverflow(column))?;
        let high = low.checked_add(span).ok_or(WireError::IdOverflow(column))?;
        edges.push(Edge::new(low, high)?);
    }
    Ok(edges)
}
