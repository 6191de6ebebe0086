//! The model surface the data are matched to: a kd-tree over the model points (kiddo's
//! immutable layout, built once), per-point normals (from the file, from the mesh, or estimated
//! from neighbours), and — when the model is a mesh — exact closest points on the triangles.
//!
//! Closest point on the mesh, exactly: the nearest vertex `v` bounds the answer (`v` is on the
//! mesh), the triangles around `v` tighten the bound to `d0`, and a bounding-volume hierarchy
//! over the triangles ([`crate::bvh`]) visits every triangle whose box is nearer than the best
//! so far. Queries do not allocate.

use crate::Error;
use crate::io::Model;
use kiddo::SquaredEuclidean;

/// kiddo's immutable kd-tree (`ImmutableKdTree`'s layout) with leaves of [`LEAF`] points:
/// nearest-vertex queries are most of the protocol's time, and leaves of 16 rather than
/// `ImmutableKdTree`'s 32 make the protocol 10–15% faster on the bundled models for about the
/// same build (leaves of 8: the same protocol, a build up to 0.5 ms slower;
/// `cargo run --profile ci -p registration --example phases`).
type Tree = kiddo::kd_tree::KdTree<
    f64,
    u32,
    kiddo::Eytzinger,
    kiddo::VecOfArenas<f64, u32, 3, LEAF>,
    3,
    LEAF,
>;
const LEAF: usize = 16;
use crate::store::Store;
use nalgebra::{Matrix3, Point3, Vector3};
use std::num::NonZero;

/// What the data points are matched to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Matching {
    /// The nearest model point (the paper's point lattice).
    Vertices,
    /// The nearest point on the mesh triangles (needs a mesh: STL, PLY with faces).
    Triangles,
}

/// Where the model normals came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum NormalSource {
    /// Read from the file.
    File,
    /// Area-weighted face normals of the mesh.
    Mesh,
    /// Principal-component fit to the nearest neighbours.
    Estimated,
}

/// Beyond this many largest-triangle radii from every vertex, ICP's triangle matching takes the
/// nearest vertex (see [`Surface::closest`]).
pub const FAR_TRIANGLES: f64 = 4.0;

/// On a point set, how far (in vertex spacings) from its nearest point a query may project
/// onto the tangent plane before the excess counts as distance (see
/// [`Surface::distance_to_surface`]).
pub const POINT_SET_REACH_SPACINGS: f64 = 10.0;

/// Neighbours used to estimate a normal.
const NORMAL_NEIGHBOURS: usize = 10;

/// The closest model point to a query.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Closest {
    /// The point on the model (metres, model frame).
    pub point: Point3<f64>,
    /// Unit surface normal there (sign arbitrary for estimated normals).
    pub normal: Vector3<f64>,
    /// Euclidean distance from the query, metres.
    pub distance: f64,
    /// Index of the nearest model vertex.
    pub vertex: u32,
}

/// What an exact triangle query leaves for the next query of the same data point (ICP's next
/// iteration, a few micrometres away): the triangles nearest to it ([`NearTriangles`]), from
/// which [`Surface::closest_hinted`] answers exactly without searching the hierarchy while the
/// point stays near.
///
/// It also keeps the point's nearest vertices ([`NearVertices`]), which answer its next
/// nearest-vertex query without the kd-tree while it stays near.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Hint {
    last: Option<NearTriangles>,
    near: Option<NearVertices>,
}

/// The triangles within [`HINT_REACH`] beyond a past query's closest point, up to
/// [`NEAR_TRIANGLES`] of them, and `bound`: every other triangle is at least `bound` from that
/// query `at`, so at least `bound − |q − at|` from a query `q` (the closest point on a triangle
/// moves by at most as much as the query). While the nearest of the kept ones (or the nearest
/// vertex, which is on the mesh too) is nearer than that, it is the answer of the whole mesh.
///
/// A set rather than the closest triangle alone: a point's closest triangle is rarely nearest
/// by much — its neighbour across the nearest edge is typically a tenth of a millimetre
/// farther, and a point above an edge or a vertex is as near to two or six — so a certificate
/// of the closest triangle alone held over moves of a few hundredths of a millimetre.
#[derive(Debug, Clone, Copy, PartialEq)]
struct NearTriangles {
    at: Point3<f64>,
    ids: [u32; NEAR_TRIANGLES],
    len: u8,
    bound: f64,
}

/// Up to [`NEAR_VERTICES`] vertices near a past query `at`, and `bound`: every other vertex is
/// farther than `bound` from `at`, so farther than `bound − |q − at|` from a query `q`. While
/// the nearest of the kept ones is nearer than that, it is the nearest vertex of all. A
/// `bound` of 0 certifies nothing: only where the point was is kept (to tell how far it
/// moved by the next query).
#[derive(Debug, Clone, Copy, PartialEq)]
struct NearVertices {
    at: Point3<f64>,
    ids: [u32; NEAR_VERTICES],
    bound: f64,
}

/// Vertices a [`Hint`] keeps for the nearest-vertex certificate.
const NEAR_VERTICES: usize = 8;

/// How far beyond the nearest vertex a hint keeps vertices (metres).
const NEAR_REACH: f64 = 5e-4;

/// A point that moved farther than this since its last query (metres) is queried plainly: its
/// run is still taking large steps, and neighbours found now would not certify the next one.
const NEAR_RENEW_MOVE: f64 = 5e-4;

/// How far beyond the closest point a hinted search keeps triangles (metres): a wider reach
/// lets a hint stand over a larger move and costs more boxes.
const HINT_REACH: f64 = 2e-4;

/// Triangles a [`Hint`] keeps for the triangle certificate (a vertex of the bundled meshes is
/// on six).
const NEAR_TRIANGLES: usize = 8;

/// Rounding allowance of a hint's certificate (metres): a margin this thin is no margin.
const HINT_SLACK: f64 = 1e-12;

/// A [`Surface`] without its kd-tree, in plain arrays: what a prepared model stores (and,
/// read back, views into its file's bytes).
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct SurfaceParts {
    pub(crate) points: Store<Point3<f64>>,
    pub(crate) normals: Store<Vector3<f64>>,
    pub(crate) normal_source: NormalSource,
    pub(crate) spacing: f64,
    pub(crate) mesh: Option<MeshParts>,
}

/// The mesh part of [`SurfaceParts`].
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct MeshParts {
    pub(crate) triangles: Store<[u32; 3]>,
    pub(crate) face_normals: Store<Vector3<f64>>,
    pub(crate) nodes: Store<crate::bvh::Node>,
    pub(crate) order: Store<u32>,
    pub(crate) max_radius: f64,
    pub(crate) offsets: Store<u32>,
    pub(crate) vertex_tris: Store<u32>,
    pub(crate) spheres: Store<[f64; 4]>,
}

#[derive(Debug)]
struct Mesh {
    triangles: Store<[u32; 3]>,
    /// Unit face normals.
    face_normals: Store<Vector3<f64>>,
    bvh: crate::bvh::Bvh,
    max_radius: f64,
    /// Triangles around each vertex, compressed: `vertex_tris[offsets[v]..offsets[v + 1]]`.
    offsets: Store<u32>,
    vertex_tris: Store<u32>,
    /// Each triangle's bounding sphere: centroid and the largest distance from it to a corner.
    /// A triangle whose sphere is farther than the best match so far cannot beat it: skipped
    /// without the exact closest-point test (most of the triangles a query's boxes hold).
    spheres: Store<[f64; 4]>,
}

/// The bounding sphere of every triangle (see `Mesh::spheres`).
fn bounding_spheres(points: &[Point3<f64>], triangles: &[[u32; 3]]) -> Vec<[f64; 4]> {
    triangles
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| points[i as usize]);
            let g = Point3::from((a.coords + b.coords + c.coords) / 3.0);
            let r = (a - g).norm().max((b - g).norm()).max((c - g).norm());
            [g.x, g.y, g.z, r]
        })
        .collect()
}

/// A model ready for closest-point queries.
#[derive(Debug)]
pub struct Surface {
    points: Store<Point3<f64>>,
    normals: Store<Vector3<f64>>,
    normal_source: NormalSource,
    tree: Tree,
    mesh: Option<Mesh>,
    spacing: f64,
}

/// The kd-tree over `points` (a model's or a prepared model's), or why it could not be built.
fn build_tree(points: &[[f64; 3]]) -> Result<Tree, &'static str> {
    Tree::new_from_slice(points).map_err(|_| "the kd-tree could not be built over the model points")
}

impl Surface {
    /// Builds the kd-tree(s) and the normals of a model.
    pub fn new(model: &Model) -> Result<Surface, Error> {
        Self::build(
            model.points.clone(),
            model.normals.clone(),
            model.triangles.as_deref(),
        )
    }

    /// [`Surface::new`] taking the model's arrays over instead of copying them (on this VM a
    /// fresh page costs ~3.5 µs: the points and normals of a 14,000-vertex model are 170 of
    /// them). The same surface, bit for bit.
    pub fn from_model(model: Model) -> Result<Surface, Error> {
        Self::build(model.points, model.normals, model.triangles.as_deref())
    }

    fn build(
        points: Vec<Point3<f64>>,
        normals: Option<Vec<Vector3<f64>>>,
        triangles: Option<&[[u32; 3]]>,
    ) -> Result<Surface, Error> {
        if points.len() < 3 {
            return Err(Error::Degenerate("a model needs at least 3 points"));
        }
        // The points as the tree takes them, without a copy (a `Point3<f64>` is three `f64`s).
        let tree = build_tree(bytemuck::cast_slice(&points)).map_err(Error::Degenerate)?;
        let mesh = match triangles {
            Some(t) if !t.is_empty() => Some(Mesh::new(&points, t)?),
            _ => None,
        };
        let n = points.len();
        let mut surface = Surface {
            points: points.into(),
            normals: Vec::new().into(),
            normal_source: NormalSource::Estimated,
            tree,
            mesh,
            spacing: 0.0,
        };
        surface.spacing = surface.median_spacing();
        let (normals, source) = match (normals, &surface.mesh) {
            (Some(v), _) if v.len() == n => (v, NormalSource::File),
            (_, Some(mesh)) => (mesh.vertex_normals(&surface), NormalSource::Mesh),
            _ => (surface.estimate_normals(), NormalSource::Estimated),
        };
        surface.normals = normals.into();
        surface.normal_source = source;
        Ok(surface)
    }

    /// Everything the surface computed from its model except the kd-tree (rebuilt in well
    /// under a millisecond), as a prepared model stores it ([`crate::prepared`]).
    pub(crate) fn to_parts(&self) -> SurfaceParts {
        SurfaceParts {
            points: self.points.clone(),
            normals: self.normals.clone(),
            normal_source: self.normal_source,
            spacing: self.spacing,
            mesh: self.mesh.as_ref().map(|m| {
                let (nodes, order) = m.bvh.parts();
                MeshParts {
                    triangles: m.triangles.clone(),
                    face_normals: m.face_normals.clone(),
                    nodes: nodes.clone(),
                    order: order.clone(),
                    max_radius: m.max_radius,
                    offsets: m.offsets.clone(),
                    vertex_tris: m.vertex_tris.clone(),
                    spheres: m.spheres.clone(),
                }
            }),
        }
    }

    /// The surface of [`Surface::to_parts`] again, its kd-tree rebuilt and its arrays taken
    /// as they are (a prepared model's: views into its file). Every length and index is checked
    /// (the parts come from a file), so that no query can go out of bounds or loop: an error
    /// names what is inconsistent. The geometry itself is the file's, sealed by its checksum.
    pub(crate) fn from_parts(p: SurfaceParts) -> Result<Surface, &'static str> {
        let n = p.points.len();
        if n < 3 {
            return Err("a model needs at least 3 points");
        }
        if p.normals.len() != n {
            return Err("the normals do not match the points");
        }
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        if !finite(bytemuck::cast_slice(&p.points))
            || !finite(bytemuck::cast_slice(&p.normals))
            || !(p.spacing >= 0.0)
        {
            return Err("a point, normal or the spacing is not a finite number");
        }
        let unit = |v: &[Vector3<f64>]| v.iter().all(|a| (a.norm() - 1.0).abs() < 1e-6);
        let tree = build_tree(bytemuck::cast_slice(&p.points))?;
        let mesh = match p.mesh {
            None => None,
            Some(m) => {
                let t = m.triangles.len();
                if t == 0 || m.triangles.iter().flatten().any(|&i| i as usize >= n) {
                    return Err("a triangle refers to a missing vertex");
                }
                if m.face_normals.len() != t
                    || !finite(bytemuck::cast_slice(&m.face_normals))
                    || !unit(&m.face_normals)
                {
                    return Err("the face normals do not match the triangles");
                }
                let offsets_ok = m.offsets.len() == n + 1
                    && m.offsets.first() == Some(&0)
                    && m.offsets.windows(2).all(|w| w[0] <= w[1])
                    && m.offsets
                        .last()
                        .is_some_and(|&l| l as usize == m.vertex_tris.len())
                    && m.vertex_tris.iter().all(|&i| (i as usize) < t);
                if !offsets_ok {
                    return Err("the triangles around the vertices are inconsistent");
                }
                if !(m.max_radius.is_finite() && m.max_radius > 0.0) {
                    return Err("the largest triangle radius is not a positive number");
                }
                if m.spheres.len() != t {
                    return Err("the triangles' bounding spheres do not match the triangles");
                }
                Some(Mesh {
                    bvh: crate::bvh::Bvh::from_parts(m.nodes, m.order, t)?,
                    spheres: m.spheres,
                    triangles: m.triangles,
                    face_normals: m.face_normals,
                    max_radius: m.max_radius,
                    offsets: m.offsets,
                    vertex_tris: m.vertex_tris,
                })
            }
        };
        Ok(Surface {
            points: p.points,
            normals: p.normals,
            normal_source: p.normal_source,
            tree,
            mesh,
            spacing: p.spacing,
        })
    }

    /// Number of model points.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// Always false: a surface has at least 3 points.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// The model points (metres).
    pub fn points(&self) -> &[Point3<f64>] {
        &self.points
    }

    /// Unit normal per model point.
    pub fn normals(&self) -> &[Vector3<f64>] {
        &self.normals
    }

    /// Where the normals came from.
    pub fn normal_source(&self) -> NormalSource {
        self.normal_source
    }

    /// Whether triangle matching is available.
    pub fn has_mesh(&self) -> bool {
        self.mesh.is_some()
    }

    /// Median distance from a model point to its nearest neighbour (metres): the vertex spacing.
    pub fn spacing(&self) -> f64 {
        self.spacing
    }

    /// [`Surface::closest_vertex`], from `hint`'s nearest vertices when they certify the
    /// answer (see [`NearVertices`]), else from the kd-tree, renewing them.
    #[inline]
    fn closest_vertex_hinted(&self, q: &Point3<f64>, hint: &mut Hint) -> Closest {
        let moved = match &hint.near {
            Some(near) => {
                let moved = (q - near.at).norm();
                if near.bound > 0.0 {
                    // The nearest kept vertex, and the next distinct one's squared distance: a
                    // tie (two vertices at one place) is left to the kd-tree, whose pick among
                    // equals is its own.
                    let (mut best, mut second) = ((f64::INFINITY, u32::MAX), f64::INFINITY);
                    for &i in &near.ids {
                        let d2 = (q - self.points[i as usize]).norm_squared();
                        if d2 < best.0 {
                            second = best.0;
                            best = (d2, i);
                        } else if i != best.1 && d2 < second {
                            second = d2;
                        }
                    }
                    let d = best.0.sqrt();
                    if best.0 < second && d + moved + HINT_SLACK < near.bound {
                        let i = best.1 as usize;
                        return Closest {
                            point: self.points[i],
                            normal: self.normals[i],
                            distance: d,
                            vertex: best.1,
                        };
                    }
                }
                moved
            }
            None => f64::INFINITY,
        };
        if moved > NEAR_RENEW_MOVE {
            // Moving fast (a new run's first steps): the neighbours would not last; note where
            // the point was.
            hint.near = Some(NearVertices {
                at: *q,
                ids: [0; NEAR_VERTICES],
                bound: 0.0,
            });
            return self.closest_vertex(q);
        }
        let v = self.closest_vertex(q);
        let reach = v.distance + NEAR_REACH;
        let mut ids = [0u32; NEAR_VERTICES];
        let mut n = 0usize;
        self.tree
            .query(&[q.x, q.y, q.z])
            .within::<SquaredEuclidean<f64>>(reach * reach)
            .unsorted()
            .visit(|r| {
                if n == 0 {
                    // The places left unused repeat a vertex kept.
                    ids = [r.item; NEAR_VERTICES];
                } else if n < NEAR_VERTICES {
                    ids[n] = r.item;
                }
                n += 1;
            });
        hint.near = Some(NearVertices {
            at: *q,
            ids,
            // More vertices within reach than kept: no certificate.
            bound: if n <= NEAR_VERTICES { reach } else { 0.0 },
        });
        v
    }

    /// [`Surface::closest_vertex`], through `hint` when there is one.
    #[inline]
    fn closest_vertex_by(&self, q: &Point3<f64>, hint: Option<&mut Hint>) -> Closest {
        match hint {
            Some(h) => self.closest_vertex_hinted(q, h),
            None => self.closest_vertex(q),
        }
    }

    /// Nearest model point.
    #[inline]
    pub fn closest_vertex(&self, q: &Point3<f64>) -> Closest {
        let r = self
            .tree
            .query(&[q.x, q.y, q.z])
            .nearest_one::<SquaredEuclidean<f64>>()
            .execute();
        let i = r.item as usize;
        Closest {
            point: self.points[i],
            normal: self.normals[i],
            distance: r.distance.sqrt(),
            vertex: r.item,
        }
    }

    /// Nearest point on the mesh triangles, exactly; falls back to the nearest vertex without a
    /// mesh.
    #[inline]
    pub fn closest_on_triangles(&self, q: &Point3<f64>) -> Closest {
        self.refine_on_triangles(q, self.closest_vertex(q))
    }

    /// The exact closest point on the triangles, from `v`, the nearest vertex to `q` (`v`
    /// itself without a mesh).
    #[inline]
    fn refine_on_triangles(&self, q: &Point3<f64>, v: Closest) -> Closest {
        let Some(mesh) = &self.mesh else {
            return v;
        };
        let mut best = v;
        let lo = mesh.offsets[v.vertex as usize] as usize;
        let hi = mesh.offsets[v.vertex as usize + 1] as usize;
        let m = mesh.slices(&self.points);
        for &t in &mesh.vertex_tris[lo..hi] {
            m.consider(t, q, &mut best);
        }
        mesh.bvh.visit(
            q,
            &mut best,
            |b| b.distance * b.distance,
            |b, t| m.consider(t, q, b),
        );
        best
    }

    /// [`Surface::closest`] and [`Surface::signed_distance_to_surface`] of one query, from one
    /// search (what the protocol asks of every point at the same pose: its residual and its
    /// distance).
    pub fn closest_and_signed_distance(
        &self,
        q: &Point3<f64>,
        matching: Matching,
    ) -> (Closest, f64) {
        self.closest_and_signed(q, matching, None)
    }

    /// [`Surface::closest_and_signed_distance`], using and renewing `hint` (see
    /// [`Surface::closest_hinted`]).
    pub fn closest_and_signed_distance_hinted(
        &self,
        q: &Point3<f64>,
        matching: Matching,
        hint: &mut Hint,
    ) -> (Closest, f64) {
        self.closest_and_signed(q, matching, Some(hint))
    }

    fn closest_and_signed(
        &self,
        q: &Point3<f64>,
        matching: Matching,
        mut hint: Option<&mut Hint>,
    ) -> (Closest, f64) {
        let v = self.closest_vertex_by(q, hint.as_deref_mut());
        let Some(mesh) = &self.mesh else {
            return (v, self.signed_point_set_distance(q, &v));
        };
        let exact = self.exact_on_triangles(mesh, q, v, hint);
        let side = (q - exact.point).dot(&exact.normal);
        let signed = if side < 0.0 {
            -exact.distance
        } else {
            exact.distance
        };
        let matched = match matching {
            Matching::Vertices => v,
            Matching::Triangles if v.distance > FAR_TRIANGLES * mesh.max_radius => v,
            Matching::Triangles => exact,
        };
        (matched, signed)
    }

    /// The exact closest point on `mesh` from `v`, the nearest vertex to `q`: searched
    /// (`refine_on_triangles`), or with a hint answered from it when it certifies the answer
    /// and searched and renewed when not.
    #[inline]
    fn exact_on_triangles(
        &self,
        mesh: &Mesh,
        q: &Point3<f64>,
        v: Closest,
        hint: Option<&mut Hint>,
    ) -> Closest {
        let Some(hint) = hint else {
            return self.refine_on_triangles(q, v);
        };
        let m = mesh.slices(&self.points);
        if let Some(k) = &hint.last {
            let moved = (q - k.at).norm();
            // The nearest kept triangle, and the next one's distance: a tie is left to the
            // search, whose pick among equals is its own.
            let (mut best, mut second) = ((f64::INFINITY, 0u32, *q), f64::INFINITY);
            for &t in &k.ids[..usize::from(k.len)] {
                let [a, b, c] = m.triangles[t as usize].map(|i| m.points[i as usize]);
                let p = closest_point_on_triangle(q, &a, &b, &c);
                let d = (q - p).norm();
                if d < best.0 {
                    second = best.0;
                    best = (d, t, p);
                } else if d < second {
                    second = d;
                }
            }
            // Every other triangle is at least `bound − moved` away. The search keeps the
            // vertex unless a triangle comes strictly nearer.
            if best.0.min(v.distance) + moved + HINT_SLACK < k.bound {
                if best.0 >= v.distance {
                    return v;
                }
                if best.0 < second {
                    return Closest {
                        point: best.2,
                        normal: m.face_normals[best.1 as usize],
                        distance: best.0,
                        vertex: v.vertex,
                    };
                }
            }
        }
        let (best, near) = m.search_with_margin(mesh, q, v);
        hint.last = Some(near);
        best
    }

    /// Closest point by the chosen matching, as ICP uses it: triangle matching is exact within
    /// [`FAR_TRIANGLES`] triangle radii of the model and takes the nearest vertex beyond.
    #[inline]
    pub fn closest(&self, q: &Point3<f64>, matching: Matching) -> Closest {
        self.closest_by(q, matching, None)
    }

    /// [`Surface::closest`], using and renewing `hint` (this data point's last query; start
    /// from `Hint::default()`): the same answer, bit for bit, with no kd-tree query while the
    /// point stays among its hint's nearest vertices, and on a mesh no search of the hierarchy
    /// while it stays within its hint's margin.
    #[inline]
    pub fn closest_hinted(&self, q: &Point3<f64>, matching: Matching, hint: &mut Hint) -> Closest {
        self.closest_by(q, matching, Some(hint))
    }

    /// [`Surface::closest_hinted`] with a hint, [`Surface::closest`] without one (a run whose
    /// hint slice is shorter than its data queries the points beyond plainly).
    #[inline]
    pub(crate) fn closest_by(
        &self,
        q: &Point3<f64>,
        matching: Matching,
        mut hint: Option<&mut Hint>,
    ) -> Closest {
        let v = self.closest_vertex_by(q, hint.as_deref_mut());
        match &self.mesh {
            Some(mesh)
                if matching == Matching::Triangles
                    && v.distance <= FAR_TRIANGLES * mesh.max_radius =>
            {
                self.exact_on_triangles(mesh, q, v, hint)
            }
            _ => v,
        }
    }

    /// Best estimate of the distance from `q` to the model surface (metres): exact on a mesh
    /// (the closest point on the triangles, so a point beyond a cropped model's edge is as far
    /// as it is); on a point set, the distance to the tangent plane at the nearest point while
    /// `q` projects within [`POINT_SET_REACH_SPACINGS`] vertex spacings of it, and beyond that
    /// the excess counts too (a CT slice model leaves up to ~8 mm between contours on
    /// near-horizontal surfaces, which the tangent plane spans). What the outlier rule and the
    /// check points use.
    pub fn distance_to_surface(&self, q: &Point3<f64>) -> f64 {
        self.signed_distance_to_surface(q).abs()
    }

    /// [`Surface::distance_to_surface`], using and renewing `hint` (see
    /// [`Surface::closest_hinted`]).
    pub fn distance_to_surface_hinted(&self, q: &Point3<f64>, hint: &mut Hint) -> f64 {
        let v = self.closest_vertex_hinted(q, hint);
        match &self.mesh {
            None => self.signed_point_set_distance(q, &v).abs(),
            Some(mesh) => self.exact_on_triangles(mesh, q, v, Some(hint)).distance,
        }
    }

    /// [`Surface::distance_to_surface`] when it is at most `limit` (metres), `None` when it is
    /// farther. On a mesh a query farther than `limit` from every vertex searches only the
    /// boxes within `limit` of it: what the outlier rule asks of a point 2–9 mm off, where the
    /// exact search visits many boxes (5–10 µs against ~1.4 µs near the surface). The same
    /// distance as [`Surface::distance_to_surface`] whenever it is returned.
    pub fn distance_to_surface_within(&self, q: &Point3<f64>, limit: f64) -> Option<f64> {
        let v = self.closest_vertex(q);
        let d = match &self.mesh {
            None => self.signed_point_set_distance(q, &v).abs(),
            // The nearest vertex is within the limit, so the exact distance is too.
            Some(_) if v.distance <= limit => self.refine_on_triangles(q, v).distance,
            // Only a triangle within the limit can answer: the search starts bounded by it (a
            // hair beyond, so that a distance of exactly `limit` is found too).
            Some(_) => {
                let reach = Closest {
                    distance: limit * (1.0 + 1e-9) + 1e-15,
                    ..v
                };
                self.refine_on_triangles(q, reach).distance
            }
        };
        (d <= limit).then_some(d)
    }

    /// [`Surface::distance_to_surface`] with a sign: positive outside (along the outward
    /// normal), negative inside. Needs outward normals: the file's, a consistently wound mesh's,
    /// or estimated ones (oriented away from the model's centroid, reliable on convex parts).
    pub fn signed_distance_to_surface(&self, q: &Point3<f64>) -> f64 {
        if self.mesh.is_some() {
            let c = self.closest_on_triangles(q);
            let side = (q - c.point).dot(&c.normal);
            if side < 0.0 { -c.distance } else { c.distance }
        } else {
            self.signed_point_set_distance(q, &self.closest_vertex(q))
        }
    }

    /// The point-set distance of [`Surface::signed_distance_to_surface`] from `c`, the nearest
    /// vertex to `q`.
    fn signed_point_set_distance(&self, q: &Point3<f64>, c: &Closest) -> f64 {
        let v = q - c.point;
        let along = v.dot(&c.normal);
        let across = (v - c.normal * along).norm();
        let excess = (across - POINT_SET_REACH_SPACINGS * self.spacing).max(0.0);
        let d = (along * along + excess * excess).sqrt();
        if along < 0.0 { -d } else { d }
    }

    fn median_spacing(&self) -> f64 {
        let two = NonZero::new(2).unwrap_or(NonZero::<usize>::MIN);
        let step = (self.points.len() / 500).max(1);
        let mut d: Vec<f64> = self
            .points
            .iter()
            .step_by(step)
            .filter_map(|p| {
                let r = self
                    .tree
                    .query(&[p.x, p.y, p.z])
                    .nearest_n::<SquaredEuclidean<f64>>(two)
                    .execute();
                r.get(1).map(|x| x.distance.sqrt())
            })
            .collect();
        if d.is_empty() {
            return 0.0;
        }
        d.sort_by(|a, b| a.total_cmp(b));
        d[d.len() / 2]
    }

    /// Normals from a principal-component fit to each point's neighbours, oriented away from the
    /// model centroid (the sign does not matter to the metrics that use them).
    fn estimate_normals(&self) -> Vec<Vector3<f64>> {
        let k =
            NonZero::new(NORMAL_NEIGHBOURS.min(self.points.len())).unwrap_or(NonZero::<usize>::MIN);
        let centre = crate::geometry::centroid(&self.points);
        self.points
            .iter()
            .map(|p| {
                let nn = self
                    .tree
                    .query(&[p.x, p.y, p.z])
                    .nearest_n::<SquaredEuclidean<f64>>(k)
                    .execute();
                let mut mean = Vector3::zeros();
                for r in &nn {
                    mean += self.points[r.item as usize].coords;
                }
                mean /= nn.len() as f64;
                let mut cov = Matrix3::zeros();
                for r in &nn {
                    let d = self.points[r.item as usize].coords - mean;
                    cov += d * d.transpose();
                }
                let eig = cov.symmetric_eigen();
                let imin = eig.eigenvalues.imin();
                let mut n: Vector3<f64> = eig.eigenvectors.column(imin).into_owned();
                if n.dot(&(p - centre)) < 0.0 {
                    n = -n;
                }
                n
            })
            .collect()
    }
}

impl Mesh {
    fn new(points: &[Point3<f64>], triangles: &[[u32; 3]]) -> Result<Mesh, Error> {
        let n = points.len();
        let mut kept = Vec::with_capacity(triangles.len());
        let mut face_normals = Vec::with_capacity(triangles.len());
        let mut max_radius: f64 = 0.0;
        for t in triangles {
            if t.iter().any(|&i| i as usize >= n) {
                return Err(Error::Degenerate("a triangle refers to a missing vertex"));
            }
            let [a, b, c] = t.map(|i| points[i as usize]);
            let cross = (b - a).cross(&(c - a));
            let len = cross.norm();
            if !(len > 0.0) {
                continue; // zero area: no surface to match
            }
            let g = Point3::from((a.coords + b.coords + c.coords) / 3.0);
            max_radius = max_radius
                .max((a - g).norm())
                .max((b - g).norm())
                .max((c - g).norm());
            kept.push(*t);
            face_normals.push(cross / len);
        }
        if kept.is_empty() {
            return Err(Error::Degenerate(
                "every triangle of the mesh has zero area",
            ));
        }
        let mut counts = vec![0u32; n + 1];
        for t in &kept {
            for &i in t {
                counts[i as usize + 1] += 1;
            }
        }
        for i in 0..n {
            counts[i + 1] += counts[i];
        }
        let offsets = counts.clone();
        let mut fill = counts;
        let mut vertex_tris = vec![0u32; offsets[n] as usize];
        for (ti, t) in kept.iter().enumerate() {
            for &i in t {
                vertex_tris[fill[i as usize] as usize] = ti as u32;
                fill[i as usize] += 1;
            }
        }
        Ok(Mesh {
            bvh: crate::bvh::Bvh::new(points, &kept),
            spheres: bounding_spheres(points, &kept).into(),
            triangles: kept.into(),
            face_normals: face_normals.into(),
            max_radius,
            offsets: offsets.into(),
            vertex_tris: vertex_tris.into(),
        })
    }

    /// Area-weighted vertex normals; vertices on no triangle (or whose faces cancel) get the
    /// neighbour estimate.
    fn vertex_normals(&self, surface: &Surface) -> Vec<Vector3<f64>> {
        let mut sums = vec![Vector3::zeros(); surface.points.len()];
        for t in self.triangles.iter() {
            let [a, b, c] = t.map(|i| surface.points[i as usize]);
            let cross = (b - a).cross(&(c - a));
            for &i in t {
                sums[i as usize] += cross;
            }
        }
        let mut fallback: Option<Vec<Vector3<f64>>> = None;
        sums.iter()
            .enumerate()
            .map(|(i, s)| {
                let len = s.norm();
                if len > 0.0 {
                    s / len
                } else {
                    fallback.get_or_insert_with(|| surface.estimate_normals())[i]
                }
            })
            .collect()
    }

    /// The arrays a triangle search reads, as slices: taken once a query, since a prepared
    /// model's are views into its file and each access through a view checks its bounds and
    /// alignment again (measured: 0.2 ms of a prepared femur's outlier rounds).
    #[inline]
    fn slices<'a>(&'a self, points: &'a [Point3<f64>]) -> MeshSlices<'a> {
        MeshSlices {
            points,
            triangles: &self.triangles,
            face_normals: &self.face_normals,
            spheres: &self.spheres,
        }
    }
}

/// See [`Mesh::slices`].
struct MeshSlices<'a> {
    points: &'a [Point3<f64>],
    triangles: &'a [[u32; 3]],
    face_normals: &'a [Vector3<f64>],
    spheres: &'a [[f64; 4]],
}

impl MeshSlices<'_> {
    /// The exact closest point from `v`, the nearest vertex (as `Surface::refine_on_triangles`
    /// finds it), and the triangles within [`HINT_REACH`] beyond it with the bound on every
    /// other's distance ([`NearTriangles`]).
    fn search_with_margin(
        &self,
        mesh: &Mesh,
        q: &Point3<f64>,
        v: Closest,
    ) -> (Closest, NearTriangles) {
        /// The nearest triangles seen, ascending: one more than a hint keeps, so that the
        /// first one left out bounds every other.
        struct Search {
            best: Closest,
            near: [(f64, u32); NEAR_TRIANGLES + 1],
            len: usize,
        }
        impl Search {
            /// How far a triangle can be and still count: within the reach of the closest
            /// point, and nearer than the last of a full list.
            fn cap(&self) -> f64 {
                let reach = self.best.distance + HINT_REACH;
                if self.len == NEAR_TRIANGLES + 1 {
                    reach.min(self.near[NEAR_TRIANGLES].0)
                } else {
                    reach
                }
            }
        }
        let mut s = Search {
            best: v,
            near: [(f64::INFINITY, 0); NEAR_TRIANGLES + 1],
            len: 0,
        };
        let consider = |s: &mut Search, t: u32| {
            // The hierarchy's leaves hold the nearest vertex's triangles again.
            if s.near[..s.len].iter().any(|&(_, u)| u == t) {
                return;
            }
            let cap = s.cap();
            let [gx, gy, gz, r] = self.spheres[t as usize];
            let (dx, dy, dz) = (q.x - gx, q.y - gy, q.z - gz);
            let reach = r + cap;
            if dx * dx + dy * dy + dz * dz >= reach * reach {
                return;
            }
            let [a, b, c] = self.triangles[t as usize].map(|i| self.points[i as usize]);
            let p = closest_point_on_triangle(q, &a, &b, &c);
            let d = (q - p).norm();
            if d < s.best.distance {
                s.best = Closest {
                    point: p,
                    normal: self.face_normals[t as usize],
                    distance: d,
                    vertex: s.best.vertex,
                };
            }
            if d < cap {
                // Insert in order; a full list drops its last.
                let mut i = s.len.min(NEAR_TRIANGLES);
                while i > 0 && s.near[i - 1].0 > d {
                    s.near[i] = s.near[i - 1];
                    i -= 1;
                }
                s.near[i] = (d, t);
                s.len = (s.len + 1).min(NEAR_TRIANGLES + 1);
            }
        };
        let lo = mesh.offsets[v.vertex as usize] as usize;
        let hi = mesh.offsets[v.vertex as usize + 1] as usize;
        for &t in &mesh.vertex_tris[lo..hi] {
            consider(&mut s, t);
        }
        mesh.bvh.visit(
            q,
            &mut s,
            |s| {
                let b = s.cap();
                b * b
            },
            consider,
        );
        // Every triangle the search left out of its list was at least its cap away when it
        // was seen, and the cap only shrinks.
        let bound = s.cap();
        let mut near = NearTriangles {
            at: *q,
            ids: [0; NEAR_TRIANGLES],
            len: 0,
            bound,
        };
        for &(d, t) in s.near[..s.len].iter().take(NEAR_TRIANGLES) {
            if d < bound {
                near.ids[usize::from(near.len)] = t;
                near.len += 1;
            }
        }
        (s.best, near)
    }

    #[inline]
    fn consider(&self, t: u32, q: &Point3<f64>, best: &mut Closest) {
        let [gx, gy, gz, r] = self.spheres[t as usize];
        let (dx, dy, dz) = (q.x - gx, q.y - gy, q.z - gz);
        let reach = r + best.distance;
        // Every point of the triangle is within r of its centroid: none can be nearer than
        // the best so far (an infinite best reaches everything).
        if dx * dx + dy * dy + dz * dz >= reach * reach {
            return;
        }
        let tri = self.triangles[t as usize];
        let [a, b, c] = tri.map(|i| self.points[i as usize]);
        let p = closest_point_on_triangle(q, &a, &b, &c);
        let d = (q - p).norm();
        if d < best.distance {
            *best = Closest {
                point: p,
                normal: self.face_normals[t as usize],
                distance: d,
                vertex: best.vertex,
            };
        }
    }
}

/// Closest point to `p` on triangle `abc` (Ericson, Real-Time Collision Detection, 5.1.5).
pub fn closest_point_on_triangle(
    p: &Point3<f64>,
    a: &Point3<f64>,
    b: &Point3<f64>,
    c: &Point3<f64>,
) -> Point3<f64> {
    let ab = b - a;
    let ac = c - a;
    let ap = p - a;
    let d1 = ab.dot(&ap);
    let d2 = ac.dot(&ap);
    if d1 <= 0.0 && d2 <= 0.0 {
        return *a;
    }
    let bp = p - b;
    let d3 = ab.dot(&bp);
    let d4 = ac.dot(&bp);
    if d3 >= 0.0 && d4 <= d3 {
        return *b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        let v = d1 / (d1 - d3);
        return a + ab * v;
    }
    let cp = p - c;
    let d5 = ab.dot(&cp);
    let d6 = ac.dot(&cp);
    if d6 >= 0.0 && d5 <= d6 {
        return *c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        let w = d2 / (d2 - d6);
        return a + ac * w;
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return b + (c - b) * w;
    }
    let denom = 1.0 / (va + vb + vc);
    let v = vb * denom;
    let w = vc * denom;
    a + ab * v + ac * w
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A flat square grid mesh of `n × n` vertices, spacing `h`, in the plane z = 0.
    fn grid(n: usize, h: f64) -> Model {
        let mut points = Vec::new();
        for j in 0..n {
            for i in 0..n {
                points.push(Point3::new(i as f64 * h, j as f64 * h, 0.0));
            }
        }
        let mut tris = Vec::new();
        for j in 0..n - 1 {
            for i in 0..n - 1 {
                let v = (j * n + i) as u32;
                tris.push([v, v + 1, v + n as u32]);
                tris.push([v + 1, v + n as u32 + 1, v + n as u32]);
            }
        }
        Model {
            points,
            triangles: Some(tris),
            ..Model::default()
        }
    }

    #[test]
    fn triangle_closest_point_regions() {
        let a = Point3::new(0.0, 0.0, 0.0);
        let b = Point3::new(1.0, 0.0, 0.0);
        let c = Point3::new(0.0, 1.0, 0.0);
        let inside = closest_point_on_triangle(&Point3::new(0.2, 0.2, 3.0), &a, &b, &c);
        assert!((inside - Point3::new(0.2, 0.2, 0.0)).norm() < 1e-15);
        assert_eq!(
            closest_point_on_triangle(&Point3::new(-1.0, -1.0, 0.0), &a, &b, &c),
            a
        );
        let edge = closest_point_on_triangle(&Point3::new(1.0, 1.0, 0.0), &a, &b, &c);
        assert!((edge - Point3::new(0.5, 0.5, 0.0)).norm() < 1e-15);
    }

    #[test]
    fn mesh_matching_finds_the_plane_and_vertex_matching_does_not() {
        let s = Surface::new(&grid(20, 0.001)).unwrap();
        assert!(s.has_mesh());
        assert_eq!(s.normal_source(), NormalSource::Mesh);
        assert!((s.spacing() - 0.001).abs() < 1e-12);
        let q = Point3::new(0.00531, 0.00777, 0.0002);
        let t = s.closest_on_triangles(&q);
        assert!((t.distance - 0.0002).abs() < 1e-12, "{}", t.distance);
        assert!((t.normal.z.abs() - 1.0).abs() < 1e-12);
        let v = s.closest_vertex(&q);
        assert!(v.distance > t.distance + 1e-4);
    }

    /// A bumpy height field over [`grid`]: triangles of varied shape and orientation.
    fn bumpy() -> Model {
        let mut m = grid(15, 0.002);
        for p in &mut m.points {
            p.z = 0.003 * (p.x * 900.0).sin() * (p.y * 700.0).cos();
        }
        m
    }

    #[test]
    fn mesh_matching_agrees_with_brute_force() {
        use rand::{RngExt, SeedableRng};
        let m = bumpy();
        let s = Surface::new(&m).unwrap();
        let tris = m.triangles.clone().unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for _ in 0..500 {
            let q = Point3::new(
                rng.random_range(-0.002..0.03),
                rng.random_range(-0.002..0.03),
                rng.random_range(-0.006..0.006),
            );
            let brute = tris
                .iter()
                .map(|t| {
                    let [a, b, c] = t.map(|i| m.points[i as usize]);
                    (q - closest_point_on_triangle(&q, &a, &b, &c)).norm()
                })
                .fold(f64::INFINITY, f64::min);
            let fast = s.closest_on_triangles(&q).distance;
            assert!((brute - fast).abs() < 1e-12, "{brute} vs {fast}");
        }
    }

    /// The bounded distance is the distance whenever it is within the limit and `None` when it
    /// is not, on a mesh (where it searches differently beyond the nearest vertex) and on a point
    /// set; limits from far below to far above the distance, and exactly at it.
    #[test]
    fn the_bounded_distance_is_the_distance_within_its_limit_and_none_beyond() {
        use rand::{RngExt, SeedableRng};
        let mut point_set = bumpy();
        point_set.triangles = None;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let mut found = [0usize; 2];
        for m in [bumpy(), point_set] {
            let s = Surface::new(&m).unwrap();
            for _ in 0..400 {
                let q = Point3::new(
                    rng.random_range(-0.004..0.032),
                    rng.random_range(-0.004..0.032),
                    rng.random_range(-0.012..0.012),
                );
                let d = s.distance_to_surface(&q);
                for limit in [0.0, d * 0.5, d * 0.999, d, d * 1.001, d * 2.0, 1.0] {
                    let got = s.distance_to_surface_within(&q, limit);
                    if d <= limit {
                        assert_eq!(got, Some(d), "limit {limit}, distance {d}");
                        found[usize::from(s.has_mesh())] += 1;
                    } else {
                        assert_eq!(got, None, "limit {limit}, distance {d}");
                    }
                }
            }
        }
        assert!(found.iter().all(|&n| n > 1000), "{found:?}");
    }

    /// A hinted query (each form) answers what the plain one answers, bit for bit, over a walk
    /// of small steps (ICP's iterations) and jumps (a restart); and most steps of up to 0.1 mm
    /// are answered from the hint (left as it was) rather than by a search (which renews it).
    #[test]
    fn a_hinted_query_answers_as_the_plain_one_and_small_steps_keep_the_hint() {
        use rand::{RngExt, SeedableRng};
        let m = bumpy();
        let s = Surface::new(&m).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let (mut kept, mut steps) = (0, 0);
        let (mut near_kept, mut near_steps) = (0, 0);
        let (mut mid_kept, mut mid_steps) = (0, 0);
        for _ in 0..100 {
            let mut q = Point3::new(
                rng.random_range(0.004..0.024),
                rng.random_range(0.004..0.024),
                rng.random_range(-0.004..0.004),
            );
            let mut hint = Hint::default();
            for k in 0..30 {
                // Small steps, and steps near and beyond what the vertices' certificate spans.
                let step = [2e-6, 2e-6, 1e-4, 2e-6, 2.5e-4, 2e-6, 4e-4, 2e-6, 6e-4, 1e-3][k % 10];
                q += nalgebra::Vector3::new(
                    rng.random_range(-step..step),
                    rng.random_range(-step..step),
                    rng.random_range(-step..step),
                );
                let before = hint;
                for matching in [Matching::Triangles, Matching::Vertices] {
                    let mut h = hint;
                    assert_eq!(
                        s.closest_hinted(&q, matching, &mut h),
                        s.closest(&q, matching)
                    );
                    let mut h = hint;
                    assert_eq!(
                        s.closest_and_signed_distance_hinted(&q, matching, &mut h),
                        s.closest_and_signed_distance(&q, matching)
                    );
                }
                let mut h = hint;
                assert_eq!(
                    s.distance_to_surface_hinted(&q, &mut h),
                    s.distance_to_surface(&q)
                );
                s.closest_hinted(&q, Matching::Triangles, &mut hint);
                if step < 1e-5 && before.last.is_some_and(|k| k.len > 0) {
                    steps += 1;
                    kept += usize::from(hint.last == before.last);
                }
                if step == 1e-4 && before.last.is_some() {
                    mid_steps += 1;
                    mid_kept += usize::from(hint.last == before.last);
                }
                if step < 1e-5 && before.near.is_some_and(|n| n.bound > 0.0) {
                    near_steps += 1;
                    near_kept += usize::from(hint.near == before.near);
                }
            }
        }
        // With the closest triangle alone for a certificate: 46% of the small steps and 18% of
        // the 0.1 mm ones (a point's neighbour across the nearest edge is barely farther).
        assert!(
            kept * 2 > steps,
            "{kept} of {steps} small steps kept their hint"
        );
        assert!(
            mid_kept * 2 > mid_steps,
            "{mid_kept} of {mid_steps} steps of 0.1 mm kept their hint"
        );
        assert!(
            near_kept * 3 > near_steps * 2,
            "{near_kept} of {near_steps} small steps kept their nearest vertices"
        );
    }

    #[test]
    fn one_search_gives_the_match_and_the_distance_the_two_queries_give() {
        use rand::{RngExt, SeedableRng};
        let mut m = bumpy();
        let mesh = Surface::new(&m).unwrap();
        m.triangles = None;
        let points = Surface::new(&m).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        // Near the surface, and far enough that triangle matching takes the nearest vertex.
        let far = FAR_TRIANGLES * mesh.mesh.as_ref().unwrap().max_radius;
        for k in 0..400 {
            let reach = if k % 2 == 0 { 0.002 } else { 3.0 * far };
            let q = Point3::new(
                rng.random_range(-0.002..0.03),
                rng.random_range(-0.002..0.03),
                rng.random_range(-reach..reach),
            );
            for s in [&mesh, &points] {
                for matching in [Matching::Vertices, Matching::Triangles] {
                    let (c, signed) = s.closest_and_signed_distance(&q, matching);
                    assert_eq!(c, s.closest(&q, matching), "{q} {matching:?}");
                    assert_eq!(signed, s.signed_distance_to_surface(&q), "{q} {matching:?}");
                }
            }
        }
    }

    #[test]
    fn a_surface_from_the_model_taken_over_is_the_surface_from_a_copy() {
        let mesh = bumpy();
        let mut points = bumpy();
        points.triangles = None;
        for m in [mesh, points] {
            let (a, b) = (
                Surface::new(&m).unwrap(),
                Surface::from_model(m.clone()).unwrap(),
            );
            assert_eq!((a.points(), a.normals()), (b.points(), b.normals()));
            assert_eq!(
                (a.spacing(), a.normal_source()),
                (b.spacing(), b.normal_source())
            );
            for q in [
                Point3::new(0.011, 0.013, 0.002),
                Point3::new(-0.001, 0.02, -0.004),
            ] {
                for matching in [Matching::Vertices, Matching::Triangles] {
                    assert_eq!(a.closest(&q, matching), b.closest(&q, matching));
                }
            }
        }
    }

    #[test]
    fn estimated_normals_of_a_plane_are_perpendicular() {
        let mut m = grid(10, 0.001);
        m.triangles = None;
        let s = Surface::new(&m).unwrap();
        assert_eq!(s.normal_source(), NormalSource::Estimated);
        assert!(s.normals().iter().all(|n| (n.z.abs() - 1.0).abs() < 1e-9));
    }
}
