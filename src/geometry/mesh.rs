//! Triangle meshes: the icosphere Deep3DLayout deforms, predicted and ground-truth
//! rooms, and the closedness check run before writing (every edge shared by exactly
//! two faces, in opposite directions); sparse row tables over a mesh's vertices.

use std::collections::HashMap;

use glam::Vec3;

/// An indexed triangle mesh, in the crate's frame ([`crate::geometry`]: camera at the
/// origin, Z up) and, for rooms, in metres.
#[derive(Clone, Debug, PartialEq)]
pub struct TriangleMesh {
    /// Vertex positions `[x, y, z]`.
    pub verts: Vec<[f32; 3]>,
    /// Triangles, three indices into `verts` each; a closed mesh's are consistently
    /// wound ([`TriangleMesh::closedness_problem`]).
    pub faces: Vec<[u32; 3]>,
}

/// The six faces of a box whose vertex `i` has bit `axis` of `i` set where it lies on
/// the high side of that axis, each a quad wound counter-clockwise seen from outside.
pub const CUBOID_QUADS: [[u32; 4]; 6] = [
    [0, 2, 3, 1],
    [4, 5, 7, 6],
    [0, 1, 5, 4],
    [2, 6, 7, 3],
    [0, 4, 6, 2],
    [1, 3, 7, 5],
];

impl TriangleMesh {
    /// The mesh in another frame; reflections reverse the faces, so outward stays out.
    pub fn in_axes(&self, axes: crate::geometry::Axes) -> Self {
        TriangleMesh {
            verts: self.verts.iter().map(|&v| axes.apply(v)).collect(),
            faces: self
                .faces
                .iter()
                .map(|&[a, b, c]| if axes.mirrors() { [a, c, b] } else { [a, b, c] })
                .collect(),
        }
    }

    /// A closed axis-aligned box from `lo` to `hi` (8 vertices, 12 faces, outward
    /// winding): the simplest room.
    pub fn cuboid(lo: [f32; 3], hi: [f32; 3]) -> Self {
        let verts = (0..8)
            .map(|i| {
                std::array::from_fn(|axis| {
                    if i >> axis & 1 == 0 {
                        lo[axis]
                    } else {
                        hi[axis]
                    }
                })
            })
            .collect();
        let faces = CUBOID_QUADS
            .iter()
            .flat_map(|q| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]])
            .collect();
        TriangleMesh { verts, faces }
    }

    /// Why the mesh is not a closed, consistently oriented surface, if it is not:
    /// an edge used by other than two faces, or twice in the same direction (a
    /// flipped face), or a vertex that is not finite.
    pub fn closedness_problem(&self) -> Option<String> {
        if let Some(i) = self
            .verts
            .iter()
            .position(|v| v.iter().any(|c| !c.is_finite()))
        {
            return Some(format!("vertex {i} is not finite"));
        }
        let mut directed: HashMap<(u32, u32), usize> = HashMap::new();
        for f in &self.faces {
            for k in 0..3 {
                *directed.entry((f[k], f[(k + 1) % 3])).or_default() += 1;
            }
        }
        for (&(a, b), &n) in &directed {
            if n > 1 {
                return Some(format!(
                    "edge {a}-{b} is used twice in the same direction (a flipped face)"
                ));
            }
            if !directed.contains_key(&(b, a)) {
                return Some(format!(
                    "edge {a}-{b} borders one face only (the mesh has a hole)"
                ));
            }
        }
        None
    }

    /// Unique undirected edges `(a, b)`, `a < b`, sorted (PyTorch3D's edge order); and for each face the indices
    /// of its edges opposite v0, v1, v2. Pairs are taken (v1,v2) of every face, then
    /// (v2,v0), then (v0,v1).
    pub fn edges(&self) -> (Vec<[u32; 2]>, Vec<[u32; 3]>) {
        let sorted = |a: u32, b: u32| if a < b { [a, b] } else { [b, a] };
        let pairs: Vec<[u32; 2]> = (0..3)
            .flat_map(|k| {
                self.faces.iter().map(move |f| match k {
                    0 => sorted(f[1], f[2]),
                    1 => sorted(f[2], f[0]),
                    _ => sorted(f[0], f[1]),
                })
            })
            .collect();
        let mut edges = pairs.clone();
        edges.sort_unstable();
        edges.dedup();
        let index = |e: &[u32; 2]| edges.binary_search(e).expect("every pair is an edge") as u32;
        let n = self.faces.len();
        let face_edges = (0..n)
            .map(|f| {
                [
                    index(&pairs[f]),
                    index(&pairs[n + f]),
                    index(&pairs[2 * n + f]),
                ]
            })
            .collect();
        (edges, face_edges)
    }

    /// One subdivision: old vertices, then every edge's midpoint in edge order; faces in
    /// four blocks `[v0,g2,g1]`, `[v1,g0,g2]`, `[v2,g1,g0]`, `[g0,g1,g2]`. Also returns the
    /// table that maps per-vertex features the same way (edge midpoint = mean of its ends).
    pub fn subdivide(&self) -> (TriangleMesh, SparseRows) {
        let (edges, face_edges) = self.edges();
        let v = self.verts.len() as u32;
        let mut verts = self.verts.clone();
        verts.extend(edges.iter().map(|&[a, b]| {
            let [p, q] = [a, b].map(|i| Vec3::from(self.verts[i as usize]));
            ((p + q) * 0.5).to_array()
        }));
        let g = |f: usize, k: usize| face_edges[f][k] + v;
        let mut faces = Vec::with_capacity(4 * self.faces.len());
        for block in 0..4 {
            for (f, &[v0, v1, v2]) in self.faces.iter().enumerate() {
                faces.push(match block {
                    0 => [v0, g(f, 2), g(f, 1)],
                    1 => [v1, g(f, 0), g(f, 2)],
                    2 => [v2, g(f, 1), g(f, 0)],
                    _ => [g(f, 0), g(f, 1), g(f, 2)],
                });
            }
        }
        let mut table = SparseRows::default();
        table.offsets.push(0);
        for i in 0..v {
            table.sources.push(i);
            table.weights.push(1.0);
            table.offsets.push(table.sources.len() as u32);
        }
        for &[a, b] in &edges {
            table.sources.extend([a, b]);
            table.weights.extend([0.5, 0.5]);
            table.offsets.push(table.sources.len() as u32);
        }
        (TriangleMesh { verts, faces }, table)
    }

    /// The undirected neighbours of every vertex (each edge in both directions), as
    /// a table of unit weights: graph convolution's neighbour sum.
    pub fn neighbours(&self) -> SparseRows {
        let (edges, _) = self.edges();
        let mut lists = vec![Vec::new(); self.verts.len()];
        for &[a, b] in &edges {
            lists[a as usize].push(b);
            lists[b as usize].push(a);
        }
        let mut table = SparseRows::default();
        table.offsets.push(0);
        for list in lists {
            table.weights.extend(std::iter::repeat_n(1.0, list.len()));
            table.sources.extend(list);
            table.offsets.push(table.sources.len() as u32);
        }
        table
    }
}

/// A sparse matrix by rows: entry k of row i adds `weights[k] * src[sources[k]]`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SparseRows {
    /// `rows + 1` offsets into `sources` and `weights`.
    pub offsets: Vec<u32>,
    /// The source index of each entry, row after row.
    pub sources: Vec<u32>,
    /// The weight of each entry, beside `sources`.
    pub weights: Vec<f32>,
}

impl SparseRows {
    /// The number of rows (one less than the offsets).
    pub fn rows(&self) -> usize {
        self.offsets.len().saturating_sub(1)
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::TriangleMesh;

    /// A closed, outward-wound tetrahedron (also used by io's writer tests).
    pub(crate) fn tetrahedron() -> TriangleMesh {
        TriangleMesh {
            verts: vec![
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [0.0, 1.0, 0.0],
                [0.0, 0.0, 1.0],
            ],
            faces: vec![[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]],
        }
    }

    #[test]
    fn closed_meshes_pass_and_broken_ones_are_named() {
        assert_eq!(tetrahedron().closedness_problem(), None);
        let mut flipped = tetrahedron();
        flipped.faces[0] = [0, 1, 2];
        assert!(flipped.closedness_problem().unwrap().contains("flipped"));
        let mut open = tetrahedron();
        open.faces.pop();
        assert!(open.closedness_problem().unwrap().contains("hole"));
        assert_eq!(
            crate::geometry::icosphere::ico_sphere(2).closedness_problem(),
            None,
            "the icosphere is closed and consistently oriented"
        );
    }
}
