//! The icosphere and its subdivision, vertex for vertex and face for face as
//! PyTorch3D's `ico_sphere` / `SubdivideMeshes` build them (docs/networks/deep3dlayout.md §2).

use crate::geometry::mesh::TriangleMesh;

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

/// PyTorch3D's `ico_sphere(level)`: level 0 as written (not normalised), each further
/// level one subdivision with every vertex then divided by its length.
pub fn ico_sphere(level: usize) -> TriangleMesh {
    let mut mesh = TriangleMesh {
        verts: LEVEL0_VERTS.to_vec(),
        faces: LEVEL0_FACES.to_vec(),
    };
    for _ in 0..level {
        mesh = mesh.subdivide().0;
        for v in &mut mesh.verts {
            let length = glam::Vec3::from(*v).length();
            v.iter_mut().for_each(|c| *c /= length);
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
        let r: Vec<f32> = m
            .verts
            .iter()
            .map(|&v| glam::Vec3::from(v).length())
            .collect();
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
