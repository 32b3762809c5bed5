//! The collision stage of a step: the broad phase, I_col for every pair in range, exact contact
//! for close pairs, crash and near-crash events, and the per-vehicle figures (peak I_col,
//! time-to-collision) the summary and the league report (docs/model.md, "Collision").

use super::{EventKind, EventRecord, PairRecord, Simulation};
use crate::metrics;
use crate::physics::collision::{self, PairEvent, PairIndex, Rect};

/// The narrow phase's answer for a pair below `collision::ICOL_FLOOR`.
const BEYOND_FLOOR: PairIndex = PairIndex {
    icol: 0.0,
    d_col_v_m: f64::INFINITY,
    d_col_u_m: f64::INFINITY,
};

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
        collision::sweep_pairs(&self.xs, &mut self.sweep, |a, b| {
            // `on_road` is ascending, so the pair stays (low, high).
            if everyone {
                candidates.push((a, b));
            } else {
                candidates.push((on_road[a as usize], on_road[b as usize]));
            }
        });
        self.pairs.clear();
        for &i in &self.world.on_road {
            self.world.vehicles[i as usize].icol = 0.0;
        }
        self.step_max_icol = 0.0;
        let t = self.clock.t_s();
        // The narrow phase of every candidate pair in parallel chunks (each reads two bodies);
        // what follows counts and gathers in pair order.
        let bodies = &self.world.bodies;
        self.threads
            .map_into(&self.candidates, &mut self.narrow, &|&(a, b)| {
                let (ba, bb) = (&bodies[a as usize], &bodies[b as usize]);
                if !(ba.active && bb.active) {
                    return None;
                }
                let (ra, rb) = (Rect::of(ba), Rect::of(bb));
                let Some(idx) = collision::index_above_floor(&ra, &rb) else {
                    return Some((BEYOND_FLOOR, false));
                };
                let contact = idx.icol > collision::REARM_ICOL && collision::intersects(&ra, &rb);
                Some((idx, contact))
            });
        for (&(a, b), narrow) in self.candidates.iter().zip(&self.narrow) {
            let Some((idx, contact)) = *narrow else {
                continue;
            };
            let (ba, bb) = (&self.world.bodies[a as usize], &self.world.bodies[b as usize]);
            let beyond = idx == BEYOND_FLOOR;
            let icol = if contact { 1.0 } else { idx.icol };
            // A pair counts in the summary where its midpoint is (`[measure]`).
            let counted = self.measure.is_none_or(|m| m.counts(t, (ba.x_m + bb.x_m) / 2.0));
            // Along the road: world x on the straight highway, s on a network's road (a pair on
            // two roads, or two lanes, has no TTC).
            let along = |b: &crate::world::vehicle::Body| b.at.map_or(b.x_m, |at| at.s);
            let same_lane = match (ba.at, bb.at) {
                (Some(pa), Some(pb)) => pa.lane == pb.lane,
                _ => ba.lane == bb.lane,
            };
            if counted && same_lane {
                let ((f, bf), bl) = if along(ba) < along(bb) {
                    ((a, ba), bb)
                } else {
                    ((b, bb), ba)
                };
                let gap = along(bl) - along(bf) - (bl.length_m + bf.length_m) / 2.0;
                if let Some(ttc) = metrics::time_to_collision(gap, bf.speed_x_mps, bl.speed_x_mps) {
                    self.world.vehicles[f as usize].stats.ttc(ttc);
                }
            }
            if beyond {
                // I_col counts as 0: no peak (every peak is at least 0), no record; the counter
                // still sees the pair, so an episode it was in ends as it would.
                let event = self.counter.update_counted(a, b, 0.0, false, counted);
                debug_assert!(event.is_none());
                continue;
            }
            for vi in [a, b] {
                let v = &mut self.world.vehicles[vi as usize];
                v.icol = v.icol.max(icol);
                v.peak_icol = v.peak_icol.max(icol);
                if counted {
                    v.stats.peak_icol = v.stats.peak_icol.max(icol);
                }
            }
            for (k, &(pa, pb)) in self.tracked_pairs.iter().enumerate() {
                if counted && (pa, pb) == (a, b) {
                    self.tracked_peaks[k] = self.tracked_peaks[k].max(icol);
                }
            }
            self.step_max_icol = self.step_max_icol.max(icol);
            if counted {
                self.max_icol = self.max_icol.max(icol);
            }
            let event = self.counter.update_counted(a, b, icol, contact, counted);
            if let Some(kind) = event {
                // Logged wherever it happens; counted only where the run measures.
                if counted {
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
                    merge: None,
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
    }
}

#[cfg(test)]
mod tests {
    use crate::scenario::Scenario;
    use crate::sim::{Simulation, Summary};

    /// Two props in one lane, the one behind 20 m/s faster: they meet about 1.3 s in, near
    /// x = 50 m, and drive through each other (props do not brake).
    fn run(measure: &str) -> Summary {
        let text = format!(
            "duration = 4.0\n[road]\nlength = 300.0\n{measure}\n\
             [[prop]]\nid = \"fast\"\nlane = 1\nx = 10.0\nspeed = 30.0\n\
             [[prop]]\nid = \"slow\"\nlane = 1\nx = 40.0\nspeed = 10.0\n"
        );
        let scenario = Scenario::from_str(&text, None).expect("scenario");
        Simulation::new(&scenario, &Default::default())
            .expect("simulation")
            .run(None)
            .expect("run")
    }

    #[test]
    fn the_summary_counts_only_the_measured_section_after_the_warm_up() {
        let all = run("");
        assert_eq!((all.crashes, all.near_crashes, all.max_icol), (1, 0, 1.0));
        assert_eq!(all.peak_icol["fast"], 1.0);
        // The same run measured over the whole road from t = 0 counts the same.
        let whole = run("[measure]\nsection = [0.0, 300.0]\nwarm_up = 0.0");
        assert_eq!((whole.crashes, whole.near_crashes, whole.max_icol), (1, 0, 1.0));
        // The contact happens near x = 50 m, 1.3 s in: outside [100, 300], and before 2 s.
        for measure in ["[measure]\nsection = [100.0, 300.0]", "[measure]\nwarm_up = 2.0"] {
            let s = run(measure);
            assert_eq!((s.crashes, s.near_crashes), (0, 0), "{measure}");
            assert!(s.max_icol < 0.5, "{measure}: max I_col {}", s.max_icol);
            assert!(s.peak_icol["fast"] < 0.5, "{measure}");
        }
    }
}
