//! Pouring trajectories: tilt of the source about the horizontal axis through its lip.

use serde::{Deserialize, Serialize};

/// The three pours of the specification (angles in degrees, times in seconds).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Trajectory {
    /// Tilt at 9 deg/s until t = 11 s (99 deg), then hold.
    Slow,
    /// Tilt at 18 deg/s until t = 10 s (180 deg), then hold.
    Fast,
    /// Tilt at 20 deg/s for 5 s (100 deg), hold, tilt back at -20 deg/s from t = 7 s to upright
    /// at t = 12 s, then hold.
    Partial,
}

impl Trajectory {
    /// All trajectories.
    pub const ALL: [Trajectory; 3] = [Trajectory::Slow, Trajectory::Fast, Trajectory::Partial];

    /// Tilt angle (degrees) at time `t` (seconds); 0 is upright, 90 is lying on its side.
    /// Times before 0 give the upright pose.
    pub fn angle_deg(self, t: f64) -> f64 {
        let t = t.max(0.0);
        match self {
            Trajectory::Slow => 9.0 * t.min(11.0),
            Trajectory::Fast => 18.0 * t.min(10.0),
            Trajectory::Partial => {
                if t <= 5.0 {
                    20.0 * t
                } else if t <= 7.0 {
                    100.0
                } else {
                    (100.0 - 20.0 * (t - 7.0)).max(0.0)
                }
            }
        }
    }
}

crate::cli_names!(Trajectory, "trajectory", {
    Slow => "slow",
    Fast => "fast",
    Partial => "partial",
});

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trajectory_angles_at_given_times() {
        let cases = [
            (Trajectory::Slow, 0.0, 0.0),
            (Trajectory::Slow, 5.0, 45.0),
            (Trajectory::Slow, 11.0, 99.0),
            (Trajectory::Slow, 14.0, 99.0),
            (Trajectory::Fast, 2.5, 45.0),
            (Trajectory::Fast, 10.0, 180.0),
            (Trajectory::Fast, 15.0, 180.0),
            (Trajectory::Partial, 2.0, 40.0),
            (Trajectory::Partial, 5.0, 100.0),
            (Trajectory::Partial, 6.5, 100.0),
            (Trajectory::Partial, 8.0, 80.0),
            (Trajectory::Partial, 12.0, 0.0),
            (Trajectory::Partial, 14.0, 0.0),
            (Trajectory::Fast, -1.0, 0.0),
        ];
        for (tr, t, want) in cases {
            assert!(
                (tr.angle_deg(t) - want).abs() < 1e-9,
                "{tr} at {t}: {}",
                tr.angle_deg(t)
            );
        }
    }

    #[test]
    fn names_round_trip() {
        for t in Trajectory::ALL {
            assert_eq!(t.name().parse::<Trajectory>().unwrap(), t);
        }
        assert!("medium"
            .parse::<Trajectory>()
            .unwrap_err()
            .to_string()
            .contains("slow, fast, partial"));
    }
}
