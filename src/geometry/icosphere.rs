//! The icosphere and its subdivision, vertex for vertex and face for face as
//! PyTorch3D's `ico_sphere` / `SubdivideMeshes` build them (deep3dlayout.md §2).

use glam::Vec3;

use crate::kernels::mesh::SparseRows;

const A: f32 = 0.5257;
const B: f32 = 0.8507;
const LEVEL0_VERTS: [[f32; 3]; 12] = [
    [-A, B, 0.0],
    [A, B, 0.0],
    [-A, -B, 0.0],
    [A, -B, 0.0],
    [0.0, -A, B],
    [0.0, A, B],
    [0.0, -A, -B],
    [0.0, A, -B],
    [B, 0.0, -A],
    [B, 0.0, A],
    [-B, 0.0, -A],
    [-B, 0.0, A],
];
const LEVEL0_FACES: [[u32; 3]; 20] = [
    [0, 11, 5],
    [0, 5, 1],
    [0, 1, 7],
    [0, 7, 10],
    [0, 10, 11],
    [1, 5, 9],
    [5, 11, 4],
    [11, 10, 2],
    [10, 7, 6],
    [7, 1, 8],
    [3, 9, 4],
    [3, 4, 2],
    [3, 2, 6],
    [3, 6, 8],
    [3, 8, 9],
    [4, 9, 5],
    [2, 4, 11],
    [6, 2, 10],
    [8, 6, 7],
    [9, 8, 1],
];

/// A triangle mesh with PyTorch3D's edge order.
#[derive(Clone, Debug, PartialEq)]
pub struct Mesh {
    pub verts: Vec<Vec3>,
    pub faces: Vec<[u32; 3]>,
}

impl Mesh {
    /// Unique undirected edges `(a, b)`, `a < b`, sorted; and for each face the indices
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
    pub fn subdivide(&self) -> (Mesh, SparseRows) {
        let (edges, face_edges) = self.edges();
        let v = self.verts.len() as u32;
        let mut verts = self.verts.clone();
        verts.extend(
            edges
                .iter()
                .map(|&[a, b]| (self.verts[a as usize] + self.verts[b as usize]) * 0.5),
        );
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
        (Mesh { verts, faces }, table)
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

/// PyTorch3D's `ico_sphere(level)`: level 0 as written (not normalised), each further
/// level one subdivision with every vertex then divided by its length.
pub fn ico_sphere(level: usize) -> Mesh {
    let mut mesh = Mesh {
        verts: LEVEL0_VERTS.iter().map(|&v| Vec3::from(v)).collect(),
        faces: LEVEL0_FACES.to_vec(),
    };
    for _ in 0..level {
        mesh = mesh.subdivide().0;
        for v in &mut mesh.verts {
            *v /= v.length();
        }
    }
    mesh
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_edges_and_faces_match_pytorch3d() {
        let m = ico_sphere(3);
        let (edges, _) = m.edges();
        assert_eq!(
            (m.verts.len(), edges.len(), m.faces.len()),
            (642, 1920, 1280)
        );
        let (m4, table) = m.subdivide();
        assert_eq!(
            (m4.verts.len(), m4.edges().0.len(), m4.faces.len()),
            (2562, 7680, 5120)
        );
        assert_eq!(table.rows(), 2562);
        // Values printed by the reference generator's implementation (PyTorch3D order).
        assert_eq!(edges[..4], [[0, 162], [0, 163], [0, 164], [0, 165]]);
        assert_eq!(ico_sphere(0).edges().1[0], [22, 1, 4]);
        assert_eq!(ico_sphere(0).edges().0[..3], [[0, 1], [0, 5], [0, 7]]);
        let r: Vec<f32> = m.verts.iter().map(|v| v.length()).collect();
        assert!(r.iter().all(|&l| (l - 1.0).abs() < 1e-6));
        let n = m.neighbours();
        assert_eq!(n.sources.len(), 2 * 1920);
        assert_eq!(
            n.offsets[1] - n.offsets[0],
            5,
            "icosahedron corners have five neighbours"
        );
    }
}
