//! Triangle meshes out: OBJ and binary PLY, and the closedness check run before
//! writing (every edge shared by exactly two faces, in opposite directions).

use std::collections::HashMap;
use std::io::Write;
use std::path::Path;

use crate::error::{Error, Result};

#[derive(Clone, Debug, PartialEq)]
pub struct TriangleMesh {
    pub verts: Vec<[f32; 3]>,
    pub faces: Vec<[u32; 3]>,
}

fn io_error(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::Input {
        name: path.display().to_string(),
        message: e.to_string(),
    }
}

impl TriangleMesh {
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

    pub fn write_obj(&self, path: &Path) -> Result<()> {
        let mut text = String::from("# pano-gpu room layout, metres, camera at the origin, Z up\n");
        for v in &self.verts {
            text += &format!("v {} {} {}\n", v[0], v[1], v[2]);
        }
        for f in &self.faces {
            text += &format!("f {} {} {}\n", f[0] + 1, f[1] + 1, f[2] + 1);
        }
        std::fs::write(path, text).map_err(|e| io_error(path, e))
    }

    pub fn write_ply(&self, path: &Path) -> Result<()> {
        let header = format!(
            "ply\nformat binary_little_endian 1.0\ncomment pano-gpu room layout, metres, Z up\n\
             element vertex {}\nproperty float x\nproperty float y\nproperty float z\n\
             element face {}\nproperty list uchar uint vertex_indices\nend_header\n",
            self.verts.len(),
            self.faces.len()
        );
        let mut body = Vec::new();
        for v in &self.verts {
            for c in v {
                body.extend_from_slice(&c.to_le_bytes());
            }
        }
        for f in &self.faces {
            body.push(3);
            for i in f {
                body.extend_from_slice(&i.to_le_bytes());
            }
        }
        let mut file = std::fs::File::create(path).map_err(|e| io_error(path, e))?;
        file.write_all(header.as_bytes())
            .and_then(|_| file.write_all(&body))
            .map_err(|e| io_error(path, e))
    }
}

#[cfg(test)]
mod tests {
    use super::TriangleMesh;

    fn tetrahedron() -> TriangleMesh {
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
        let sphere = crate::geometry::icosphere::ico_sphere(2);
        let mesh = TriangleMesh {
            verts: sphere.verts.iter().map(|v| v.to_array()).collect(),
            faces: sphere.faces,
        };
        assert_eq!(
            mesh.closedness_problem(),
            None,
            "the icosphere is closed and consistently oriented"
        );
    }
}
