//! The collision stage of a step: the broad phase, I_col for every pair in range, exact contact
//! for close pairs, crash and near-crash events, and the per-vehicle figures (peak I_col,
//! time-to-collision) the summary and the league report (docs/model.md, "Collision").

use super::{EventKind, EventRecord, PairRecord, Simulation};
use crate::metrics;
use crate::physics::collision::{self, PairEvent, Rect};

impl Simulation {
    /// Broad phase, I_col for every pair in range, exact contact for close pairs, events.
    pub(super) fn collide(&mut self) {
        let step = self.clock.step;
        // Only the vehicles on the road take part: one that has left costs nothing, however
        // many have left before it.
        let (on_road, bodies) = (&self.world.on_road, &self.world.bodies);
        let everyone = on_road.len() == bodies.len();
        self.xs.clear();
        if everyone {
            self.xs.extend(bodies.iter().map(|b| b.x_m));
        } else {
            self.xs.extend(on_road.iter().map(|&i| bodies[i as usize].x_m));
        }
        self.candidates.clear();
        let candidates = &mut self.candidates;
        collision::sweep_pairs(&self.xs, &mut self.sweep_order, |a, b| {
            // `on_road` is ascending, so the pair stays (low, high).
            if everyone {
                candidates.push((a, b));
            } else {
                candidates.push((on_road[a as usize], on_road[b as usize]));
            }
        });
        // Deterministic pair order, independent of how the sweep visited them.
        self.candidates.sort_unstable();
        self.pairs.clear();
        for &i in &self.world.on_road {
            self.world.vehicles[i as usize].icol = 0.0;
        }
        self.step_max_icol = 0.0;
        for &(a, b) in &self.candidates {
            let (ba, bb) = (self.world.bodies[a as usize], self.world.bodies[b as usize]);
            if !(ba.active && bb.active) {
                continue;
            }
            let (ra, rb) = (Rect::of(&ba), Rect::of(&bb));
            let idx = collision::collision_index(&ra, &rb);
            let contact = idx.icol > collision::REARM_ICOL && collision::intersects(&ra, &rb);
            let icol = if contact { 1.0 } else { idx.icol };
            for vi in [a, b] {
                let v = &mut self.world.vehicles[vi as usize];
                v.icol = v.icol.max(icol);
                v.peak_icol = v.peak_icol.max(icol);
            }
            if ba.lane == bb.lane {
                let (f, l) = if ba.x_m < bb.x_m { (a, b) } else { (b, a) };
                let (bf, bl) = (self.world.bodies[f as usize], self.world.bodies[l as usize]);
                let gap = bl.x_m - bf.x_m - (bl.length_m + bf.length_m) / 2.0;
                if let Some(ttc) = metrics::time_to_collision(gap, bf.speed_x_mps, bl.speed_x_mps) {
                    self.world.vehicles[f as usize].stats.ttc(ttc);
                }
            }
            for (k, &(pa, pb)) in self.tracked_pairs.iter().enumerate() {
                if (pa, pb) == (a, b) {
                    self.tracked_peaks[k] = self.tracked_peaks[k].max(icol);
                }
            }
            self.step_max_icol = self.step_max_icol.max(icol);
            if let Some(kind) = self.counter.update(a, b, icol, contact) {
                let same_plugin = {
                    let (va, vb) = (&self.world.vehicles[a as usize], &self.world.vehicles[b as usize]);
                    (va.is_driven() && vb.is_driven() && va.label == vb.label).then(|| va.label.clone())
                };
                for vi in [a, b] {
                    let st = &mut self.world.vehicles[vi as usize].stats;
                    match kind {
                        PairEvent::NearCrash => st.near_crashes += 1,
                        PairEvent::Crash { was_near_crash } => {
                            st.crashes += 1;
                            if was_near_crash {
                                st.near_crashes -= 1;
                            }
                        }
                    }
                }
                if let Some(label) = same_plugin {
                    let e = self.shared_events.entry(label).or_default();
                    match kind {
                        PairEvent::NearCrash => e.1 += 1,
                        PairEvent::Crash { was_near_crash } => {
                            e.0 += 1;
                            if was_near_crash {
                                e.1 -= 1;
                            }
                        }
                    }
                }
                self.events.push(EventRecord {
                    step,
                    kind: match kind {
                        PairEvent::NearCrash => EventKind::NearCrash,
                        PairEvent::Crash { .. } => EventKind::Crash,
                    },
                    vehicle: a,
                    other: Some(b),
                    from_lane: self.world.vehicles[a as usize].lane,
                    to_lane: self.world.vehicles[b as usize].lane,
                    icol,
                });
            }
            self.pairs.push(PairRecord {
                a,
                b,
                icol,
                d_col_v_m: idx.d_col_v_m,
                d_col_u_m: idx.d_col_u_m,
                contact,
            });
        }
        self.max_icol = self.max_icol.max(self.step_max_icol);
    }
}
