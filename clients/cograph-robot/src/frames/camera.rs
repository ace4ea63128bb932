//! [`Camera`]: the pinhole intrinsics of `camera.json`.

use serde::{Deserialize, Serialize};

use super::FrameError;

/// Pinhole intrinsics and the depth image's unit. The optical frame is x
/// right, y down, z forward (the depth axis).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Camera {
    /// Focal length along x, pixels.
    pub fx: f32,
    /// Focal length along y, pixels.
    pub fy: f32,
    /// Principal point x, pixels.
    pub cx: f32,
    /// Principal point y, pixels.
    pub cy: f32,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Metres per unit of the 16-bit depth image (0.001: millimetres).
    pub depth_scale: f32,
}

impl Camera {
    /// A 640 × 480 camera with a 62° horizontal field of view (Kinect-like).
    pub fn vga() -> Self {
        Self::scaled(640, 480)
    }

    /// The VGA camera's field of view at another resolution.
    pub fn scaled(width: u32, height: u32) -> Self {
        let f = 525.0 * width as f32 / 640.0;
        Self {
            fx: f,
            fy: f,
            cx: (width as f32 - 1.0) / 2.0,
            cy: (height as f32 - 1.0) / 2.0,
            width,
            height,
            depth_scale: 0.001,
        }
    }

    /// Checks that every field is usable.
    pub fn validate(&self) -> Result<(), FrameError> {
        let positive = [self.fx, self.fy, self.depth_scale]
            .iter()
            .all(|v| v.is_finite() && *v > 0.0);
        let finite = self.cx.is_finite() && self.cy.is_finite();
        let sized = (1..=16384).contains(&self.width) && (1..=16384).contains(&self.height);
        if positive && finite && sized {
            Ok(())
        } else {
            Err(FrameError::Invalid(format!(
                "camera.json: focal lengths and depth_scale must be positive, the image 1 to 16384 pixels a side: {self:?}"
            )))
        }
    }

    /// Pixels per image.
    pub fn pixels(&self) -> usize {
        self.width as usize * self.height as usize
    }

    /// The optical-frame point at pixel (u, v) with depth `z` metres.
    pub fn back_project(&self, u: f32, v: f32, z: f32) -> [f32; 3] {
        [(u - self.cx) / self.fx * z, (v - self.cy) / self.fy * z, z]
    }
}
