//! The supervisor π_H of [`Arm`](super::Arm).

use fleet_framework::prelude::*;

use super::{Arm, ArmConfig};

/// The supervisor: resolved-rate inverse kinematics with obstacle avoidance (see the module).
#[derive(Clone, Debug)]
pub struct ArmSupervisor {
    pub(super) config: ArmConfig,
}

/// The end effector's speed per metre of distance to its target, 1/s.
const GAIN: f32 = 4.0;
/// How far above the wall the end effector passes, metres.
const CLEARANCE: f32 = 0.12;
/// Links closer than this to the wall or the table (beyond their radius) are pushed away, m.
const INFLUENCE: f32 = 0.06;
/// The push at contact, m/s.
const REPULSION: f32 = 2.0;

impl ArmSupervisor {
    /// The supervisor for arms of `config`.
    pub fn new(config: &ArmConfig) -> Self {
        Self { config: config.clone() }
    }

    /// Joint velocities for joint angles `q` and goal `goal` (an observation's parts).
    pub fn action(&self, q: [f32; 3], goal: [f32; 2], out: &mut [f32]) {
        let c = &self.config;
        let points = c.forward(q);
        let tip = points[3];
        let [wx, ww, wh] = c.wall;
        let (left, top) = (wx - ww / 2.0, wh);
        // Over the wall first: while the end effector is on the near side and low, it rises
        // towards a point above the wall's near edge; once high enough, it heads for the goal.
        let above = top + CLEARANCE;
        let target = if tip[0] < wx + ww / 2.0 + c.link_radius.get() && tip[1] < above - 0.02 {
            [tip[0].min(left - CLEARANCE / 2.0).max(tip[0] - 0.1), above + 0.02]
        } else if tip[0] < wx + ww / 2.0 + CLEARANCE {
            [goal[0].max(wx + ww / 2.0 + CLEARANCE), above.max(goal[1])]
        } else {
            goal
        };
        let mut v = [GAIN * (target[0] - tip[0]), GAIN * (target[1] - tip[1])];
        let speed = v[0].hypot(v[1]);
        let cap = 0.6;
        if speed > cap {
            v = [v[0] * cap / speed, v[1] * cap / speed];
        }
        // Jacobian of the tip position: column k is the tip's velocity for joint k at unit speed.
        let mut jac = [[0.0f32; 3]; 2];
        for k in 0..3 {
            let p = points[k];
            jac[0][k] = -(tip[1] - p[1]);
            jac[1][k] = tip[0] - p[0];
        }
        // Damped pseudo-inverse: J⁺ = Jᵀ (J Jᵀ + λ² I)⁻¹.
        let lambda2 = 0.01;
        let a = jac[0].iter().map(|x| x * x).sum::<f32>() + lambda2;
        let b = jac[0].iter().zip(&jac[1]).map(|(x, y)| x * y).sum::<f32>();
        let d = jac[1].iter().map(|x| x * x).sum::<f32>() + lambda2;
        let det = a * d - b * b;
        let inv = [[d / det, -b / det], [-b / det, a / det]];
        let mut pinv = [[0.0f32; 2]; 3];
        for k in 0..3 {
            for r in 0..2 {
                pinv[k][r] = jac[0][k] * inv[0][r] + jac[1][k] * inv[1][r];
            }
        }
        // Null space: an elbow-up posture, and away from the joint limits.
        let posture = [q[0], -1.0, -0.9];
        let null: Vec<f32> = (0..3).map(|k| 1.5 * (posture[k] - q[k])).collect();
        let mut jn = [0.0f32; 2];
        for r in 0..2 {
            jn[r] = (0..3).map(|k| jac[r][k] * null[k]).sum();
        }
        let repel = self.repulsion(&points);
        let limit = c.max_speed.get();
        for k in 0..3 {
            let task = pinv[k][0] * v[0] + pinv[k][1] * v[1];
            let projected = null[k] - (pinv[k][0] * jn[0] + pinv[k][1] * jn[1]);
            out[k] = (task + projected + repel[k]).clamp(-limit, limit);
        }
    }

    /// Joint velocities that push every link away from the wall and the table when it comes
    /// within [`INFLUENCE`] of them: a repulsive velocity at points along each link, mapped to
    /// the joints through that point's Jacobian transposed.
    fn repulsion(&self, points: &[[f32; 2]; 4]) -> [f32; 3] {
        let c = &self.config;
        let [wx, ww, wh] = c.wall;
        let reach = INFLUENCE + c.link_radius.get();
        let mut out = [0.0f32; 3];
        for link in 0..3 {
            for s in [0.25f32, 0.5, 0.75, 1.0] {
                let (a, b) = (points[link], points[link + 1]);
                let p = [a[0] + s * (b[0] - a[0]), a[1] + s * (b[1] - a[1])];
                // The nearest point of the wall, and the table's surface below.
                let nearest = [p[0].clamp(wx - ww / 2.0, wx + ww / 2.0), p[1].clamp(0.0, wh)];
                let mut push = [0.0f32; 2];
                let (dx, dy) = (p[0] - nearest[0], p[1] - nearest[1]);
                let d = dx.hypot(dy);
                if d < reach {
                    let (nx, ny) = if d > 1e-6 { (dx / d, dy / d) } else { (0.0, 1.0) };
                    let strength = REPULSION * (1.0 - d / reach);
                    push = [push[0] + strength * nx, push[1] + strength * ny];
                }
                if p[1] < reach {
                    push[1] += REPULSION * (1.0 - p[1].max(0.0) / reach);
                }
                if push == [0.0, 0.0] {
                    continue;
                }
                for (j, o) in out.iter_mut().enumerate().take(link + 1) {
                    let r = [p[0] - points[j][0], p[1] - points[j][1]];
                    *o += -r[1] * push[0] + r[0] * push[1];
                }
            }
        }
        out
    }
}

impl Supervisor<Arm> for ArmSupervisor {
    fn act(&mut self, env: &Arm, i: usize, _rng: &mut FleetRng, action: &mut [f32]) {
        self.action(env.angles(i), env.goal(i), action);
    }

    fn save_state(&self) -> Result<Vec<u8>, StateError> {
        Ok(Vec::new()) // nothing changes between calls
    }

    fn restore_state(&mut self, _state: &[u8]) -> Result<(), StateError> {
        Ok(())
    }
}
