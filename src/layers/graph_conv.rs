//! Graph convolution on a mesh (Deep3DLayout, after Pixel2Mesh):
//! `y = w0(h) + sum over the vertex's neighbours j of w1(h_j)`.

use crate::error::Result;
use crate::geometry::mesh::SparseRows;
use crate::graph::{Graph, TensorId};
use crate::kernels::Activation;
use crate::layers::linear;
use crate::weights::Vars;

/// The graph conv of module `vs` (`w0`, `w1`, both `nn.Linear`) to `out` features over
/// `h` `[vertices, in]`, summing over `neighbours` (a mesh's, `Mesh::neighbours`);
/// node `{path}`.
pub fn graph_conv(
    g: &mut Graph,
    vs: &Vars,
    h: TensorId,
    neighbours: &SparseRows,
    out: usize,
) -> Result<TensorId> {
    let (w0, w1) = (vs.pp("w0"), vs.pp("w1"));
    let own = linear(g, &w0, w0.path(), h, out, Activation::Identity)?;
    let sent = linear(g, &w1, w1.path(), h, out, Activation::Identity)?;
    g.gather_rows(vs.path(), sent, Some(own), neighbours)
}
