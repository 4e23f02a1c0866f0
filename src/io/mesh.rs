//! Triangle meshes in and out: OBJ in (tobj); OBJ, binary PLY and binary glTF out.

use std::path::Path;

use super::{io_error, write_file};
use crate::error::Result;
use crate::geometry::mesh::TriangleMesh;

impl TriangleMesh {
    /// Reads the triangles of every object in a Wavefront OBJ file (polygons are
    /// triangulated, materials ignored; vertices renumbered in the order the faces
    /// use them); a file without faces is an error.
    pub fn read_obj(path: &Path) -> Result<Self> {
        let options = tobj::LoadOptions {
            triangulate: true,
            single_index: true,
            ..Default::default()
        };
        let (models, _) = tobj::load_obj(path, &options).map_err(|e| io_error(path, e))?;
        let mut mesh = TriangleMesh {
            verts: Vec::new(),
            faces: Vec::new(),
        };
        for m in models {
            let base = mesh.verts.len() as u32;
            mesh.verts
                .extend(m.mesh.positions.chunks(3).map(|p| [p[0], p[1], p[2]]));
            mesh.faces.extend(
                m.mesh
                    .indices
                    .chunks(3)
                    .map(|f| [base + f[0], base + f[1], base + f[2]]),
            );
        }
        if mesh.faces.is_empty() {
            return Err(io_error(path, "has no faces"));
        }
        Ok(mesh)
    }

    /// Writes the mesh in `axes` by the extension of `path`: .obj, .ply (binary) or
    /// .glb (binary glTF), metres, the camera at the origin; the file says the frame.
    pub fn write(&self, path: &Path, axes: crate::geometry::Axes) -> Result<()> {
        let mesh = self.in_axes(axes);
        let frame = format!(
            "pano-gpu room layout, metres, camera at the origin, {}",
            axes.describe()
        );
        match path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_lowercase)
            .as_deref()
        {
            Some("obj") => mesh.write_obj(path, &frame),
            Some("ply") => mesh.write_ply(path, &frame),
            Some("glb") => mesh.write_glb(path, &frame),
            _ => Err(io_error(
                path,
                "unknown mesh format (use .obj, .ply or .glb)",
            )),
        }
    }

    fn write_obj(&self, path: &Path, frame: &str) -> Result<()> {
        let mut text = format!("# {frame}\n");
        for v in &self.verts {
            text += &format!("v {} {} {}\n", v[0], v[1], v[2]);
        }
        for f in &self.faces {
            text += &format!("f {} {} {}\n", f[0] + 1, f[1] + 1, f[2] + 1);
        }
        write_file(path, text.as_bytes())
    }

    fn write_ply(&self, path: &Path, frame: &str) -> Result<()> {
        let header = format!(
            "ply\nformat binary_little_endian 1.0\ncomment {frame}\n\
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
        write_file(path, &[header.as_bytes(), &body].concat())
    }
}

impl TriangleMesh {
    /// Binary glTF 2.0 (.glb): one mesh, float positions and u32 indices, `frame` in
    /// the asset's `extras` (glTF viewers expect [`crate::geometry::Axes::YUp`]).
    fn write_glb(&self, path: &Path, frame: &str) -> Result<()> {
        let mut bin: Vec<u8> = Vec::new();
        for v in &self.verts {
            for c in v {
                bin.extend_from_slice(&c.to_le_bytes());
            }
        }
        let positions_len = bin.len();
        for f in &self.faces {
            for i in f {
                bin.extend_from_slice(&i.to_le_bytes());
            }
        }
        let indices_len = bin.len() - positions_len;
        let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
        for v in &self.verts {
            for k in 0..3 {
                lo[k] = lo[k].min(v[k]);
                hi[k] = hi[k].max(v[k]);
            }
        }
        let gltf = serde_json::json!({
            "asset": {"version": "2.0", "generator": "pano-gpu", "extras": {"frame": frame}},
            "scene": 0,
            "scenes": [{"nodes": [0]}],
            "nodes": [{"mesh": 0}],
            "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1}]}],
            "buffers": [{"byteLength": bin.len()}],
            "bufferViews": [
                {"buffer": 0, "byteOffset": 0, "byteLength": positions_len, "target": 34962},
                {"buffer": 0, "byteOffset": positions_len, "byteLength": indices_len, "target": 34963},
            ],
            "accessors": [
                {"bufferView": 0, "componentType": 5126, "count": self.verts.len(), "type": "VEC3",
                 "min": lo, "max": hi},
                {"bufferView": 1, "componentType": 5125, "count": 3 * self.faces.len(), "type": "SCALAR"},
            ],
        });
        let json = gltf.to_string();
        let mut json = json.into_bytes();
        json.resize(json.len().next_multiple_of(4), b' ');
        bin.resize(bin.len().next_multiple_of(4), 0);
        let total = 12 + 8 + json.len() + 8 + bin.len();
        let mut out = Vec::with_capacity(total);
        out.extend_from_slice(b"glTF");
        out.extend_from_slice(&2u32.to_le_bytes());
        out.extend_from_slice(&(total as u32).to_le_bytes());
        out.extend_from_slice(&(json.len() as u32).to_le_bytes());
        out.extend_from_slice(b"JSON");
        out.extend_from_slice(&json);
        out.extend_from_slice(&(bin.len() as u32).to_le_bytes());
        out.extend_from_slice(b"BIN\0");
        out.extend_from_slice(&bin);
        write_file(path, &out)
    }
}

#[cfg(test)]
mod tests {
    use super::TriangleMesh;

    #[test]
    fn a_cuboid_is_closed_outward_and_reads_back_from_obj() {
        let m = TriangleMesh::cuboid([-1.0, -2.0, -0.5], [3.0, 1.0, 2.0]);
        assert_eq!(m.closedness_problem(), None);
        // Divergence theorem: the signed volume of an outward surface is its volume.
        let volume: f32 = m
            .faces
            .iter()
            .map(|f| {
                let [a, b, c] = f.map(|i| glam::Vec3::from_array(m.verts[i as usize]));
                a.dot(b.cross(c)) / 6.0
            })
            .sum();
        assert!((volume - 4.0 * 3.0 * 2.5).abs() < 1e-4, "volume {volume}");
        let path = std::env::temp_dir().join(format!("pano-gpu-{}.obj", std::process::id()));
        m.write(&path, crate::geometry::Axes::Network).unwrap();
        let back = TriangleMesh::read_obj(&path);
        std::fs::write(&path, "v 0 0 0\n").unwrap();
        let empty = TriangleMesh::read_obj(&path);
        let _ = std::fs::remove_file(&path);
        // The same triangles (tobj renumbers the vertices in the order faces use them).
        let triangles = |m: &TriangleMesh| -> Vec<[[f32; 3]; 3]> {
            m.faces
                .iter()
                .map(|f| f.map(|i| m.verts[i as usize]))
                .collect()
        };
        assert_eq!(triangles(&back.unwrap()), triangles(&m));
        assert!(empty.err().unwrap().to_string().contains("no faces"));
        let missing = TriangleMesh::read_obj(std::path::Path::new("/nonexistent/room.obj"));
        assert!(
            missing
                .err()
                .unwrap()
                .to_string()
                .contains("/nonexistent/room.obj")
        );
    }

    #[test]
    fn glb_holds_the_mesh() {
        let m = crate::geometry::mesh::tests::tetrahedron();
        let path = std::env::temp_dir().join(format!("pano-gpu-{}.glb", std::process::id()));
        m.write(&path, crate::geometry::Axes::Network).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let _ = std::fs::remove_file(&path);
        assert_eq!(&bytes[..4], b"glTF");
        assert_eq!(
            u32::from_le_bytes(bytes[8..12].try_into().unwrap()) as usize,
            bytes.len()
        );
        let json_len = u32::from_le_bytes(bytes[12..16].try_into().unwrap()) as usize;
        let json: serde_json::Value = serde_json::from_slice(&bytes[20..20 + json_len]).unwrap();
        assert_eq!(json["accessors"][0]["count"], 4);
        assert_eq!(json["accessors"][1]["count"], 12);
        let bin = &bytes[20 + json_len + 8..];
        let z3 = f32::from_le_bytes(bin[3 * 12 + 8..3 * 12 + 12].try_into().unwrap());
        assert_eq!(z3, 1.0, "vertex 3 is (0, 0, 1)");
        let last_index = u32::from_le_bytes(bin[48 + 44..48 + 48].try_into().unwrap());
        assert_eq!(last_index, 2, "face 3 is (0, 3, 2)");
    }
}
