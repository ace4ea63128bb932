//! [`OccupancyGrid`]: the 2-D map in the ROS map_server format, `map.yaml`
//! (image, resolution, origin, negate, occupied_thresh, free_thresh) and a
//! binary PGM image whose top row is the map's largest y.

use serde::{Deserialize, Serialize};

use super::FrameError;

/// `map.yaml`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MapYaml {
    /// The PGM file, relative to the YAML's folder.
    pub image: String,
    /// Metres per cell.
    pub resolution: f32,
    /// World pose of the image's lower-left pixel: x, y, yaw (yaw must be 0 here).
    pub origin: [f32; 3],
    /// Whether white means occupied.
    #[serde(default)]
    pub negate: u8,
    /// Occupancy probability above which a cell is occupied.
    pub occupied_thresh: f32,
    /// Occupancy probability below which a cell is free.
    pub free_thresh: f32,
}

impl MapYaml {
    /// Parses `map.yaml`.
    pub fn parse(yaml: &str) -> Result<Self, FrameError> {
        yaml_serde::from_str(yaml).map_err(|e| FrameError::Invalid(format!("map.yaml: {e}")))
    }
}

/// Cells occupied or not, in the robot's map frame.
#[derive(Clone, Debug, PartialEq)]
pub struct OccupancyGrid {
    /// Metres per cell.
    pub resolution: f32,
    /// World x, y of cell (0, 0)'s lower-left corner.
    pub origin: [f32; 2],
    /// Cells along x.
    pub width: usize,
    /// Cells along y.
    pub height: usize,
    /// Row-major from the bottom row (y = origin y) up.
    pub occupied: Vec<bool>,
}

impl OccupancyGrid {
    /// An empty grid covering `[min, max]` in x and y.
    pub fn empty(min: [f32; 2], max: [f32; 2], resolution: f32) -> Self {
        let width = (((max[0] - min[0]) / resolution).ceil() as usize).max(1);
        let height = (((max[1] - min[1]) / resolution).ceil() as usize).max(1);
        Self {
            resolution,
            origin: min,
            width,
            height,
            occupied: vec![false; width * height],
        }
    }

    /// The cell holding (x, y), if inside.
    pub fn cell(&self, x: f32, y: f32) -> Option<(usize, usize)> {
        let cx = ((x - self.origin[0]) / self.resolution).floor();
        let cy = ((y - self.origin[1]) / self.resolution).floor();
        (cx >= 0.0 && cy >= 0.0 && (cx as usize) < self.width && (cy as usize) < self.height)
            .then_some((cx as usize, cy as usize))
    }

    /// Marks every cell of the rectangle `[min, max]` occupied.
    pub fn fill(&mut self, min: [f32; 2], max: [f32; 2]) {
        let r = self.resolution;
        let mut y = min[1];
        while y <= max[1] {
            let mut x = min[0];
            while x <= max[0] {
                if let Some((cx, cy)) = self.cell(x, y) {
                    self.occupied[cy * self.width + cx] = true;
                }
                x += r / 2.0;
            }
            y += r / 2.0;
        }
    }

    /// The grid with every cell within `margin` metres (along each axis) of
    /// an occupied one occupied too.
    pub fn dilated(&self, margin: f32) -> Self {
        let r = (margin / self.resolution).ceil().max(0.0) as usize;
        let mut out = self.clone();
        if r == 0 {
            return out;
        }
        for cy in 0..self.height {
            for cx in 0..self.width {
                if !self.occupied[cy * self.width + cx] {
                    continue;
                }
                for y in cy.saturating_sub(r)..(cy + r + 1).min(self.height) {
                    for x in cx.saturating_sub(r)..(cx + r + 1).min(self.width) {
                        out.occupied[y * self.width + x] = true;
                    }
                }
            }
        }
        out
    }

    /// Whether an occupied cell lies on the segment from `a` to `b`
    /// (cells visited by a walk at a quarter cell per step).
    pub fn blocked(&self, a: [f32; 2], b: [f32; 2]) -> bool {
        let len = (b[0] - a[0]).hypot(b[1] - a[1]);
        let steps = ((len / (self.resolution / 4.0)).ceil() as usize).max(1);
        (0..=steps).any(|i| {
            let t = i as f32 / steps as f32;
            let (x, y) = (a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]));
            self.cell(x, y)
                .is_some_and(|(cx, cy)| self.occupied[cy * self.width + cx])
        })
    }

    /// Reads `map.yaml` (the text) and its PGM image (the bytes).
    pub fn parse(yaml: &str, pgm: &[u8]) -> Result<Self, FrameError> {
        Self::from_meta(&MapYaml::parse(yaml)?, pgm)
    }

    /// The grid of an already read `map.yaml` and its PGM image.
    pub fn from_meta(meta: &MapYaml, pgm: &[u8]) -> Result<Self, FrameError> {
        if !(meta.resolution.is_finite() && meta.resolution > 0.0) || meta.origin[2] != 0.0 {
            return Err(FrameError::Invalid(
                "map.yaml: resolution must be positive and the origin's yaw 0".into(),
            ));
        }
        let (width, height, pixels) = parse_pgm(pgm)?;
        let mut occupied = vec![false; width * height];
        for row in 0..height {
            for col in 0..width {
                let v = pixels[row * width + col] as f32 / 255.0;
                let p = if meta.negate != 0 { v } else { 1.0 - v };
                // Image row 0 is the top: the grid's last row.
                occupied[(height - 1 - row) * width + col] = p > meta.occupied_thresh;
            }
        }
        Ok(Self {
            resolution: meta.resolution,
            origin: [meta.origin[0], meta.origin[1]],
            width,
            height,
            occupied,
        })
    }

    /// `map.yaml` naming `image`, and the PGM bytes.
    pub fn to_files(&self, image: &str) -> (String, Vec<u8>) {
        let meta = MapYaml {
            image: image.into(),
            resolution: self.resolution,
            origin: [self.origin[0], self.origin[1], 0.0],
            negate: 0,
            occupied_thresh: 0.65,
            free_thresh: 0.196,
        };
        // Serialising a plain struct cannot fail.
        let yaml = yaml_serde::to_string(&meta).expect("map.yaml serialises");
        let mut pgm = format!("P5\n{} {}\n255\n", self.width, self.height).into_bytes();
        for row in (0..self.height).rev() {
            for col in 0..self.width {
                pgm.push(if self.occupied[row * self.width + col] {
                    0
                } else {
                    254
                });
            }
        }
        (yaml, pgm)
    }
}

// A binary PGM (P5, maxval ≤ 255) by hand: a three-field header and the
// bytes; an image crate would bring a large dependency tree for it.
fn parse_pgm(bytes: &[u8]) -> Result<(usize, usize, Vec<u8>), FrameError> {
    let bad = |why: &str| FrameError::Invalid(format!("map.pgm: {why}"));
    let mut fields = Vec::new();
    let mut i = 0;
    while fields.len() < 4 {
        // Skip whitespace and comments, then read one token.
        while i < bytes.len() && (bytes[i].is_ascii_whitespace() || bytes[i] == b'#') {
            if bytes[i] == b'#' {
                while i < bytes.len() && bytes[i] != b'\n' {
                    i += 1;
                }
            } else {
                i += 1;
            }
        }
        let start = i;
        while i < bytes.len() && !bytes[i].is_ascii_whitespace() {
            i += 1;
        }
        if start == i {
            return Err(bad("truncated header"));
        }
        fields.push(String::from_utf8_lossy(&bytes[start..i]).into_owned());
    }
    i += 1; // the single whitespace byte after maxval
    if fields[0] != "P5" {
        return Err(bad("not a binary PGM (P5)"));
    }
    let num = |s: &str| s.parse::<usize>().map_err(|_| bad("bad header number"));
    let (w, h, max) = (num(&fields[1])?, num(&fields[2])?, num(&fields[3])?);
    if max == 0 || max > 255 || w == 0 || h == 0 || w.saturating_mul(h) > 1 << 28 {
        return Err(bad("unsupported size or maxval"));
    }
    let data = bytes
        .get(i..i + w * h)
        .ok_or_else(|| bad("truncated pixels"))?;
    let scale = 255.0 / max as f32;
    Ok((
        w,
        h,
        data.iter().map(|&v| (v as f32 * scale) as u8).collect(),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_wall_blocks_lines_across_it_and_survives_the_files() {
        let mut g = OccupancyGrid::empty([0.0, 0.0], [10.0, 4.0], 0.05);
        g.fill([4.95, 0.0], [5.05, 4.0]);
        assert!(g.blocked([4.0, 2.0], [6.0, 2.0]));
        assert!(!g.blocked([1.0, 1.0], [4.0, 3.5]));
        let (yaml, pgm) = g.to_files("map.pgm");
        let back = OccupancyGrid::parse(&yaml, &pgm).unwrap();
        assert_eq!(back, g);
        assert!(OccupancyGrid::parse(&yaml, b"P5\n3 3\n255\n").is_err());
        assert!(OccupancyGrid::parse("resolution: -1", &pgm).is_err());
    }

    #[test]
    fn a_grown_grid_blocks_lines_that_graze_a_door_frame() {
        // A wall at x = 5 with a door from y = 1.5 to 2.5.
        let mut g = OccupancyGrid::empty([0.0, 0.0], [10.0, 4.0], 0.05);
        g.fill([4.95, 0.0], [5.05, 1.5]);
        g.fill([4.95, 2.5], [5.05, 4.0]);
        let (through, grazing) = (([4.0, 2.0], [6.0, 2.0]), ([4.0, 1.6], [6.0, 1.5]));
        assert!(!g.blocked(through.0, through.1) && !g.blocked(grazing.0, grazing.1));
        let grown = g.dilated(0.1);
        assert!(
            !grown.blocked(through.0, through.1),
            "the door's middle stays open"
        );
        assert!(grown.blocked(grazing.0, grazing.1));
        assert_eq!(g.dilated(0.0), g);
    }
}
