//! Haptic devices behind one trait: read a pose, write a force, say the device's limits.
//! [`ScriptedDevice`] replays a pose trajectory (tests, benchmarks); the UDP bridge
//! ([`super::udp::UdpDevice`]) serves an external driver program.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::contact::{InstrumentMotion, InstrumentPose, Keyframe};

/// What a device can render.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct DeviceLimits {
    /// Largest force it renders, newtons (larger forces are cut to this, keeping direction).
    pub max_force_n: f64,
    /// Stiffest spring it renders stably, N/m (the local model's stiffness is clamped to it).
    pub max_stiffness_n_per_m: f64,
    /// Largest torque it renders, N m; 0 for a device that senses its rotation but renders
    /// only force (a Touch): the torque is then not sent, and the rotation still changes the
    /// force through the local model.
    pub max_torque_n_m: f64,
    /// Stiffest rotational spring it renders stably, N m / rad: with `max_stiffness_n_per_m`
    /// it sets the length `L = sqrt(this / max_stiffness_n_per_m)` by which a rotation is
    /// weighed against a translation when the 6-DOF model is clamped.
    pub max_rotational_stiffness_n_m_per_rad: f64,
}

impl Default for DeviceLimits {
    /// Of the order of a desktop device (a Geomagic Touch renders about 3.3 N and about
    /// 1 N/mm, and no torque). The rotational stiffness is the translational one at 7 mm,
    /// about a blade's half-width (`L` = 7 mm): a placeholder to be set from a 6-DOF device's
    /// data sheet.
    fn default() -> Self {
        Self {
            max_force_n: 3.3,
            max_stiffness_n_per_m: 1000.0,
            max_torque_n_m: 0.0,
            max_rotational_stiffness_n_m_per_rad: 1000.0 * 0.007 * 0.007,
        }
    }
}

impl DeviceLimits {
    /// `L`, metres: a rotation of `theta` weighs as a translation of `L theta` (see
    /// [`DeviceLimits::max_rotational_stiffness_n_m_per_rad`]).
    pub fn rotation_length_m(&self) -> f64 {
        if self.max_stiffness_n_per_m > 0.0 {
            (self.max_rotational_stiffness_n_m_per_rad / self.max_stiffness_n_per_m).sqrt()
        } else {
            0.0
        }
    }
}

/// Why a device could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum DeviceError {
    /// A trajectory file could not be read or parsed.
    #[error("{file}: line {line}: {what}")]
    Trajectory {
        /// The file.
        file: PathBuf,
        /// 1-based line.
        line: usize,
        /// What was wrong and what was expected.
        what: String,
    },
    /// Input/output (a socket).
    #[error("{0}")]
    Io(#[from] std::io::Error),
}

/// A haptic device driving one instrument.
pub trait HapticDevice: Send {
    /// What the device can render.
    fn limits(&self) -> DeviceLimits;
    /// The device's pose at loop time `time_s`, or `None` when it has given none yet (a bridge
    /// with no client).
    fn read_pose(&mut self, time_s: f64) -> Option<InstrumentPose>;
    /// Sends the force (newtons) and torque (N m) the tissue puts on the instrument.
    fn write_force(&mut self, time_s: f64, force_n: [f64; 3], torque_n_m: [f64; 3]);
}

/// A device that replays a pose trajectory: keyframes interpolated as an instrument's
/// keyframe motion is, held before the first and after the last.
#[derive(Clone, Debug)]
pub struct ScriptedDevice {
    motion: InstrumentMotion,
    limits: DeviceLimits,
    /// Forces written, `(time_s, force_n)` (the log a test reads).
    pub written: Vec<(f64, [f64; 3])>,
    /// Keep the forces written (off for long wall-clock runs).
    pub keep_written: bool,
}

impl ScriptedDevice {
    /// A device following `motion` (an instrument's own scripted motion, say).
    pub fn new(motion: InstrumentMotion, limits: DeviceLimits) -> Self {
        Self { motion, limits, written: Vec::new(), keep_written: false }
    }

    /// A device replaying a trajectory file: CSV lines `time_s,x_m,y_m,z_m` or
    /// `time_s,x_m,y_m,z_m,qw,qx,qy,qz` (orientation as a unit quaternion; `default_orientation`
    /// where absent), times increasing; `#` starts a comment, a first line that does not start
    /// with a number is a header.
    pub fn from_file(path: &Path, default_orientation: [f64; 4], limits: DeviceLimits) -> Result<Self, DeviceError> {
        let text = std::fs::read_to_string(path).map_err(|e| DeviceError::Trajectory {
            file: path.to_owned(),
            line: 0,
            what: format!("cannot read: {e}"),
        })?;
        let keys = parse_trajectory(&text, default_orientation).map_err(|(line, what)| DeviceError::Trajectory {
            file: path.to_owned(),
            line,
            what,
        })?;
        Ok(Self::new(InstrumentMotion::Keyframes(keys), limits))
    }
}

/// Parses a trajectory's text (see [`ScriptedDevice::from_file`]); the error is the 1-based
/// line and what was wrong.
pub fn parse_trajectory(text: &str, default_orientation: [f64; 4]) -> Result<Vec<Keyframe>, (usize, String)> {
    let mut keys: Vec<Keyframe> = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let line = raw.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        let values: Result<Vec<f64>, _> = fields.iter().map(|f| f.parse::<f64>()).collect();
        let Ok(v) = values else {
            if keys.is_empty() && fields.first().is_some_and(|f| f.parse::<f64>().is_err()) && i == first_line(text) {
                continue; // a header
            }
            return Err((i + 1, format!("expected numbers, found {line:?}")));
        };
        if v.len() != 4 && v.len() != 8 {
            return Err((
                i + 1,
                format!("expected 4 values (t, x, y, z) or 8 (t, x, y, z, qw, qx, qy, qz), found {}", v.len()),
            ));
        }
        if let Some(bad) = v.iter().find(|x| !x.is_finite()) {
            return Err((i + 1, format!("expected finite values, found {bad}")));
        }
        if let Some(last) = keys.last()
            && v[0] <= last.time_s
        {
            return Err((i + 1, format!("expected a time after {} s, found {} s", last.time_s, v[0])));
        }
        let orientation = if v.len() == 8 {
            let q = [v[4], v[5], v[6], v[7]];
            let norm = q.iter().map(|c| c * c).sum::<f64>().sqrt();
            if !(norm > 1e-6) {
                return Err((i + 1, "expected a non-zero quaternion".into()));
            }
            q.map(|c| c / norm)
        } else {
            default_orientation
        };
        keys.push(Keyframe { time_s: v[0], pose: InstrumentPose { position_m: [v[1], v[2], v[3]], orientation } });
    }
    if keys.is_empty() {
        return Err((0, "expected at least one pose line (t, x, y, z)".into()));
    }
    Ok(keys)
}

fn first_line(text: &str) -> usize {
    text.lines().position(|l| !l.split('#').next().unwrap_or("").trim().is_empty()).unwrap_or(0)
}

impl HapticDevice for ScriptedDevice {
    fn limits(&self) -> DeviceLimits {
        self.limits
    }

    fn read_pose(&mut self, time_s: f64) -> Option<InstrumentPose> {
        Some(self.motion.pose(time_s))
    }

    fn write_force(&mut self, time_s: f64, force_n: [f64; 3], _torque_n_m: [f64; 3]) {
        if self.keep_written {
            self.written.push((time_s, force_n));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_trajectory_parses_with_a_header_and_names_the_bad_line() {
        let q = [1.0, 0.0, 0.0, 0.0];
        let keys = parse_trajectory("time_s,x,y,z\n0,0,0,0\n0.5,0,0,-0.001 # down\n", q).expect("parse");
        assert_eq!(keys.len(), 2);
        assert_eq!(keys[1].pose.position_m[2], -0.001);
        let (line, what) = parse_trajectory("0,0,0,0\n0.1,0,0\n", q).expect_err("3 values");
        assert_eq!(line, 2);
        assert!(what.contains("expected 4 values"), "{what}");
        let (line, what) = parse_trajectory("0,0,0,0\n0,1,0,0\n", q).expect_err("time");
        assert!(line == 2 && what.contains("after 0 s"), "{what}");
        let (line, _) = parse_trajectory("0,0,0,0\nx,1,0,0\n", q).expect_err("text");
        assert_eq!(line, 2);
        assert!(parse_trajectory("# nothing\n", q).is_err());
    }
}
