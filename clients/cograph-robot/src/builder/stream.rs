//! [`stream_deltas`]: a run's frames (a folder or a bag) through the builder, in order, with a
//! delta of what changed every N frames (and after the last).

use std::time::{Duration, Instant};

use cograph_core::graph::{GraphDelta, RobotName};

use super::{BuilderConfig, DeltaTracker, GraphBuilder};
use crate::frames::{FrameError, FrameSource};

/// How a folder streamed.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StreamStats {
    /// Frames processed.
    pub frames: usize,
    /// Deltas emitted.
    pub deltas: usize,
    /// Time spent reading and decoding frame files.
    pub reading: Duration,
    /// Time spent building (frames into objects, nodes, edges, deltas).
    pub building: Duration,
}

/// Why streaming stopped.
#[derive(Debug, thiserror::Error)]
pub enum StreamError<E: std::error::Error + 'static> {
    /// A frame could not be read or used.
    #[error(transparent)]
    Frame(#[from] FrameError),
    /// The delta's receiver failed.
    #[error("delta {seq}: {source}")]
    Emit {
        /// The delta's seq.
        seq: u64,
        /// Its error.
        source: E,
    },
}

/// Who the deltas are from and how often they go.
#[derive(Clone, Debug)]
pub struct StreamOptions {
    /// The robot.
    pub robot: RobotName,
    /// Its compass heading, when it has one.
    pub heading: Option<f32>,
    /// A delta every this many frames (at least 1).
    pub every: usize,
    /// Feature dimension.
    pub dim: usize,
    /// The label vocabulary's names, by index.
    pub labels: Vec<String>,
    /// Builder parameters.
    pub builder: BuilderConfig,
}

/// Builds `source` frame by frame and hands each delta to `emit` (which may
/// block: retries happen there, so deltas leave in order, each once
/// accepted); `progress` sees each frame index.
pub fn stream_deltas<E: std::error::Error + 'static>(
    source: &dyn FrameSource,
    options: &StreamOptions,
    mut emit: impl FnMut(GraphDelta) -> Result<(), E>,
    mut progress: impl FnMut(usize),
) -> Result<StreamStats, StreamError<E>> {
    let mut builder = GraphBuilder::new(
        options.builder.clone(),
        source.camera(),
        options.dim,
        options.labels.clone(),
        source.grid().cloned(),
    );
    let mut tracker = DeltaTracker::new(options.robot.clone(), options.heading);
    let mut stats = StreamStats::default();
    let every = options.every.max(1);
    let len = source.len();
    let mut frames = source.frames(options.dim);
    for i in 0..len {
        let t = Instant::now();
        let frame = frames
            .next()
            .ok_or_else(|| FrameError::Invalid(format!("no frame {i}")))??;
        stats.reading += t.elapsed();
        let t = Instant::now();
        builder.add_frame(&frame)?;
        let due = (i + 1) % every == 0 || i + 1 == len;
        let delta = due.then(|| {
            builder.consolidate();
            let nodes = builder.nodes();
            let edges = builder.edges(&nodes);
            tracker.next(nodes, edges, &builder.explored())
        });
        stats.building += t.elapsed();
        stats.frames += 1;
        if let Some(Some(d)) = delta {
            let seq = d.seq;
            emit(d).map_err(|source| StreamError::Emit { seq, source })?;
            stats.deltas += 1;
        }
        progress(i);
    }
    Ok(stats)
}
