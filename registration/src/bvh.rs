//! A bounding-volume hierarchy over the mesh triangles for exact closest-point queries: boxes
//! split at the median centroid along their longest axis, four triangles a leaf, stored flat;
//! a query descends nearest box first and skips every box farther than the best point found
//! so far. Started from the triangles around the nearest vertex (a tight bound near the
//! surface), it visits a few dozen boxes and about ten triangles: several times cheaper than a
//! radius search over the triangle centroids (`cargo bench -p tka-lab --bench
//! registration`). Queries do not allocate.

use crate::store::Store;
use nalgebra::Point3;

/// Triangles per leaf.
const LEAF: usize = 4;
/// Deepest descent a query can need (the tree of 2³² triangles is 31 levels deep).
const STACK: usize = 64;

/// A box of the hierarchy. `repr(C)` with no padding: a prepared model stores the nodes as
/// these bytes and reads them in place.
#[derive(Debug, Clone, Copy, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
pub(crate) struct Node {
    pub(crate) lo: [f64; 3],
    pub(crate) hi: [f64; 3],
    /// Leaf: first index into `order`; interior: index of the left child (the right is next).
    pub(crate) start: u32,
    /// Triangles of a leaf; 0 for an interior node.
    pub(crate) count: u32,
}

/// The hierarchy (triangle indices in the caller's numbering).
#[derive(Debug, Clone, PartialEq)]
pub struct Bvh {
    nodes: Store<Node>,
    order: Store<u32>,
}

/// The bounding box of triangle `t`.
#[inline]
fn triangle_box(points: &[Point3<f64>], t: &[u32; 3]) -> ([f64; 3], [f64; 3]) {
    let [a, b, c] = t.map(|i| points[i as usize]);
    (
        [
            a.x.min(b.x).min(c.x),
            a.y.min(b.y).min(c.y),
            a.z.min(b.z).min(c.z),
        ],
        [
            a.x.max(b.x).max(c.x),
            a.y.max(b.y).max(c.y),
            a.z.max(b.z).max(c.z),
        ],
    )
}

/// The box around `triangles` (the union of their boxes).
fn bounds<'a>(
    points: &[Point3<f64>],
    triangles: impl Iterator<Item = &'a [u32; 3]>,
) -> ([f64; 3], [f64; 3]) {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for t in triangles {
        let (a, b) = triangle_box(points, t);
        for k in 0..3 {
            lo[k] = lo[k].min(a[k]);
            hi[k] = hi[k].max(b[k]);
        }
    }
    (lo, hi)
}

impl Bvh {
    /// Builds the hierarchy over `triangles` (vertex indices into `points`).
    ///
    /// The build touches little memory: on this VM a fresh page costs ~3.5 µs to fault in, so
    /// the arrays a build allocates weigh as much as its arithmetic (docs/registration.md,
    /// *Speed*). Each triangle's centroid travels beside its index through the median
    /// selections (no gather through the indices, no per-node copy), and the boxes are taken
    /// from the corners when the topology is done (no array of per-triangle boxes).
    pub fn new(points: &[Point3<f64>], triangles: &[[u32; 3]]) -> Bvh {
        let mut items: Vec<([f64; 3], u32)> = triangles
            .iter()
            .enumerate()
            .map(|(i, t)| {
                let [a, b, c] = t.map(|i| points[i as usize]);
                (
                    [
                        (a.x + b.x + c.x) / 3.0,
                        (a.y + b.y + c.y) / 3.0,
                        (a.z + b.z + c.z) / 3.0,
                    ],
                    i as u32,
                )
            })
            .collect();
        let (lo, hi) = bounds(points, triangles.iter());
        let mut nodes = Vec::with_capacity(2 * triangles.len() / LEAF + 1);
        let empty = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
        nodes.push(Node {
            lo,
            hi,
            start: 0,
            count: triangles.len() as u32,
        });
        // Topology first, splitting at the median centroid along the longest side of the
        // parent's box (children are always pushed after their parent), boxes bottom-up after.
        let mut work = vec![(0usize, 0usize, triangles.len(), lo, hi)];
        while let Some((node, start, end, lo, hi)) = work.pop() {
            if end - start <= LEAF {
                continue;
            }
            let axis = (0..3)
                .max_by(|&a, &b| (hi[a] - lo[a]).total_cmp(&(hi[b] - lo[b])))
                .unwrap_or(0);
            let part = &mut items[start..end];
            let mid = part.len() / 2;
            part.select_nth_unstable_by(mid, |a, b| a.0[axis].total_cmp(&b.0[axis]));
            let cut = part[mid].0[axis];
            let left = nodes.len();
            for (s, e, side) in [(start, start + mid, 0), (start + mid, end, 1)] {
                let (mut clo, mut chi) = (lo, hi);
                if side == 0 {
                    chi[axis] = cut;
                } else {
                    clo[axis] = cut;
                }
                nodes.push(Node {
                    lo: empty.0,
                    hi: empty.1,
                    start: s as u32,
                    count: (e - s) as u32,
                });
                work.push((nodes.len() - 1, s, e, clo, chi));
            }
            nodes[node].start = left as u32;
            nodes[node].count = 0;
        }
        let order: Vec<u32> = items.iter().map(|&(_, i)| i).collect();
        drop(items);
        for i in (0..nodes.len()).rev() {
            let n = nodes[i];
            let (lo, hi) = if n.count > 0 {
                let s = n.start as usize;
                let ids = &order[s..s + n.count as usize];
                bounds(points, ids.iter().map(|&t| &triangles[t as usize]))
            } else {
                let (l, r) = (nodes[n.start as usize], nodes[n.start as usize + 1]);
                (
                    [
                        l.lo[0].min(r.lo[0]),
                        l.lo[1].min(r.lo[1]),
                        l.lo[2].min(r.lo[2]),
                    ],
                    [
                        l.hi[0].max(r.hi[0]),
                        l.hi[1].max(r.hi[1]),
                        l.hi[2].max(r.hi[2]),
                    ],
                )
            };
            nodes[i].lo = lo;
            nodes[i].hi = hi;
        }
        Bvh {
            nodes: nodes.into(),
            order: order.into(),
        }
    }

    /// The nodes and the triangle order, as [`crate::prepared`] stores them.
    pub(crate) fn parts(&self) -> (&Store<Node>, &Store<u32>) {
        (&self.nodes, &self.order)
    }

    /// A hierarchy read back from a prepared model: checked so that a query stays in bounds
    /// and terminates (children after their parent, leaves inside `order`, every triangle
    /// index below `triangles`), whatever the file says.
    pub(crate) fn from_parts(
        nodes: Store<Node>,
        order: Store<u32>,
        triangles: usize,
    ) -> Result<Bvh, &'static str> {
        if nodes.is_empty() {
            return Err("the triangle hierarchy is empty");
        }
        if order.len() != triangles || order.iter().any(|&t| t as usize >= triangles) {
            return Err("the triangle hierarchy's order does not match the triangles");
        }
        for (i, n) in nodes.iter().enumerate() {
            let (s, c) = (n.start as usize, n.count as usize);
            let ok = if c > 0 {
                s.checked_add(c).is_some_and(|e| e <= order.len())
            } else {
                s > i && s + 1 < nodes.len()
            };
            let finite = n.lo.iter().chain(&n.hi).all(|v| !v.is_nan());
            if !ok || !finite {
                return Err("a node of the triangle hierarchy is out of range");
            }
        }
        Ok(Bvh { nodes, order })
    }

    /// Calls `visit(state, triangle)` for every triangle whose box is nearer to `q` than
    /// `bound(state)` (a squared distance, re-read after each visit, so `visit` may tighten it).
    #[inline]
    pub fn visit<S>(
        &self,
        q: &Point3<f64>,
        state: &mut S,
        bound: impl Fn(&S) -> f64,
        mut visit: impl FnMut(&mut S, u32),
    ) {
        let qa = [q.x, q.y, q.z];
        let d2 = |n: &Node| -> f64 {
            let mut s = 0.0;
            for ((lo, hi), q) in n.lo.iter().zip(&n.hi).zip(&qa) {
                let d = (lo - q).max(q - hi).max(0.0);
                s += d * d;
            }
            s
        };
        // The arrays as slices once: a prepared model's are views into its file, and each
        // access through a view checks its bounds and alignment again.
        let (nodes, order): (&[Node], &[u32]) = (&self.nodes, &self.order);
        // Each node waits with its box's squared distance, computed once when its parent was
        // opened; a child already beyond the bound is not pushed at all.
        let mut stack = [(0u32, 0.0f64); STACK];
        let mut top = 0usize;
        let Some(root) = nodes.first() else {
            return;
        };
        stack[top] = (0, d2(root));
        top += 1;
        while top > 0 {
            top -= 1;
            let (i, d) = stack[top];
            if d >= bound(state) {
                continue;
            }
            let n = &nodes[i as usize];
            if n.count > 0 {
                let s = n.start as usize;
                for &t in &order[s..s + n.count as usize] {
                    visit(state, t);
                }
                continue;
            }
            let (l, r) = (n.start, n.start + 1);
            let (dl, dr) = (d2(&nodes[l as usize]), d2(&nodes[r as usize]));
            // Nearer child on top of the stack, visited first.
            let (near, far) = if dl <= dr {
                ((l, dl), (r, dr))
            } else {
                ((r, dr), (l, dl))
            };
            let b = bound(state);
            if far.1 < b && top < STACK {
                stack[top] = far;
                top += 1;
            }
            if near.1 < b && top < STACK {
                stack[top] = near;
                top += 1;
            }
        }
    }
}
