//! A road's `<planView>`: its `<geometry>` elements, each a piece of the reference line, with
//! every number checked as it is read.

use roxmltree::Node;

use super::elements::{MAX_COORD_M, MAX_CURVATURE, MAX_ROAD_LENGTH_M, Reader, Result, RoadSite, children};
use crate::road::geometry::{ParamRange, Piece, ReferenceLine, Shape};

impl Reader<'_, '_> {
    pub(super) fn plan_view(
        &mut self,
        node: Node,
        road_length: f64,
        site: &mut RoadSite,
    ) -> Result<ReferenceLine> {
        let mut line = ReferenceLine::default();
        for g in children(node, "geometry") {
            let s = self.num(g, "s")?;
            let x = self.num(g, "x")?;
            let y = self.num(g, "y")?;
            let hdg = self.num(g, "hdg")?;
            let length = self.num(g, "length")?;
            if x.abs() > MAX_COORD_M || y.abs() > MAX_COORD_M {
                return Err(self.error(
                    g,
                    format!("({x}, {y}) is more than {MAX_COORD_M} m from the origin"),
                    Some("coordinates are in metres"),
                ));
            }
            if length < 0.0 || s < 0.0 || length > MAX_ROAD_LENGTH_M || s > MAX_ROAD_LENGTH_M {
                return Err(self.error(g, format!("s = {s}, length = {length}: neither may be negative or more than the road's greatest length, 100 km"), None));
            }
            // Checked here, before the line is sampled, so that the samples stay within what the
            // road's length allows.
            if s + length > road_length + super::check::MAX_S_MISMATCH_M {
                return Err(self.error(
                    g,
                    format!(
                        "the geometry runs to s = {}, past the road's length {road_length}",
                        s + length
                    ),
                    Some("`length` of the road is the sum of its geometries' lengths"),
                ));
            }
            if length < 1e-9 {
                self.ignore(g, "a geometry of length 0 adds nothing to the line");
                continue;
            }
            let shape_node = g.children().find(|c| c.is_element()).ok_or_else(|| {
                self.error(
                    g,
                    "the geometry has no shape".into(),
                    Some("one of <line/>, <arc>, <spiral>, <poly3>, <paramPoly3>"),
                )
            })?;
            let curvature = |v: f64, what: &str| -> Result<f64> {
                if v.abs() > MAX_CURVATURE {
                    Err(self.error(
                        shape_node,
                        format!("{what} {v} is a radius under {} m", 1.0 / MAX_CURVATURE),
                        Some("curvature is 1/radius in 1/m"),
                    ))
                } else {
                    Ok(v)
                }
            };
            let shape = match shape_node.tag_name().name() {
                "line" => Shape::Line,
                "arc" => Shape::Arc {
                    curvature: curvature(self.num(shape_node, "curvature")?, "curvature")?,
                },
                "spiral" => Shape::Spiral {
                    curv_start: curvature(self.num(shape_node, "curvStart")?, "curvStart")?,
                    curv_end: curvature(self.num(shape_node, "curvEnd")?, "curvEnd")?,
                },
                "poly3" => Shape::Poly3 {
                    a: self.num(shape_node, "a")?,
                    b: self.num(shape_node, "b")?,
                    c: self.num(shape_node, "c")?,
                    d: self.num(shape_node, "d")?,
                },
                "paramPoly3" => {
                    let mut u = [0.0; 4];
                    let mut v = [0.0; 4];
                    for (i, k) in ["a", "b", "c", "d"].iter().enumerate() {
                        u[i] = self.num(shape_node, &format!("{k}U"))?;
                        v[i] = self.num(shape_node, &format!("{k}V"))?;
                    }
                    let range = match shape_node.attribute("pRange").unwrap_or("normalized") {
                        "normalized" => ParamRange::Normalized,
                        "arcLength" => ParamRange::ArcLength,
                        r => {
                            return Err(self.error(
                                shape_node,
                                format!("pRange=\"{r}\" is neither arcLength nor normalized"),
                                None,
                            ));
                        }
                    };
                    Shape::ParamPoly3 { u, v, range }
                }
                other => {
                    return Err(self.error(
                        shape_node,
                        format!("<{other}> is not a planView shape"),
                        Some("one of <line/>, <arc>, <spiral>, <poly3>, <paramPoly3>"),
                    ));
                }
            };
            site.geometry.push(g.range().start);
            line.pieces.push(Piece::new(s, x, y, hdg, length, shape));
        }
        if line.pieces.is_empty() {
            return Err(self.error(node, "the planView has no geometry".into(), None));
        }
        Ok(line)
    }
}
