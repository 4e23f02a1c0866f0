//! The memory plan: which shared activation buffer holds each tensor. Tensors share a
//! buffer when their lifetimes (producer .. last reader) do not overlap.

use super::{Graph, TensorId};

/// Where the plan put each tensor.
#[derive(Clone, Debug, PartialEq, Eq)]
pub(super) struct MemoryPlan {
    /// The buffer of each tensor (reshapes share their source's); `None` for constants
    /// and tensors nothing computes.
    pub slot_of: Vec<Option<usize>>,
    /// Bytes of each buffer.
    pub sizes: Vec<u64>,
    /// Per node: it writes its output over its main input (see [`super::Op::in_place`]).
    pub in_place: Vec<bool>,
}

/// Assigns every tensor that needs storage to a shared buffer. Walks the nodes in
/// order; a buffer is free again after the last node that reads any tensor in it.
/// Pure: the same graph always gets the same plan, with no device involved.
pub(super) fn plan_memory(graph: &Graph) -> MemoryPlan {
    let n_tensors = graph.tensors.len();
    let root = |t: TensorId| graph.tensors[t.0].alias_of.unwrap_or(t).0;
    let mut last_use = vec![None::<usize>; n_tensors];
    for (i, node) in graph.nodes.iter().enumerate() {
        for &t in &node.inputs {
            last_use[root(t)] = Some(i);
        }
    }
    for &t in &graph.outputs {
        last_use[root(t)] = Some(usize::MAX);
    }
    let mut slot_of = vec![None; n_tensors];
    let mut sizes: Vec<u64> = Vec::new();
    let mut free: Vec<usize> = Vec::new();
    let allocate = |t: usize, sizes: &mut Vec<u64>, free: &mut Vec<usize>| {
        let need = (graph.tensors[t].len() as u64 * 4).next_multiple_of(16);
        let best_fit = free
            .iter()
            .enumerate()
            .filter(|&(_, &s)| sizes[s] >= need)
            .min_by_key(|&(_, &s)| sizes[s])
            .or_else(|| free.iter().enumerate().max_by_key(|&(_, &s)| sizes[s]))
            .map(|(i, _)| i);
        let slot = match best_fit {
            Some(i) => free.swap_remove(i),
            None => {
                sizes.push(0);
                sizes.len() - 1
            }
        };
        sizes[slot] = sizes[slot].max(need);
        slot
    };
    let release = |t: usize, slot_of: &[Option<usize>], free: &mut Vec<usize>| {
        if let Some(s) = slot_of[t] {
            free.push(s);
        }
    };
    for &t in &graph.inputs {
        slot_of[t.0] = Some(allocate(t.0, &mut sizes, &mut free));
    }
    for &t in &graph.inputs {
        if last_use[t.0].is_none() {
            release(t.0, &slot_of, &mut free);
        }
    }
    let mut in_place = vec![false; graph.nodes.len()];
    for (i, node) in graph.nodes.iter().enumerate() {
        let out = node.output.0;
        // An op that may overwrite its main input does so when nothing reads that input
        // later and it is the graph's to reuse (no input, output or constant), and no
        // other input of the node lives in it.
        let main = root(node.inputs[0]);
        in_place[i] = node.op.in_place()
            && last_use[main] == Some(i)
            && !graph.inputs.iter().any(|t| t.0 == main)
            && graph.tensors[main].constant.is_none()
            && graph.tensors[main].len() == graph.tensors[out].len()
            && node.inputs[1..].iter().all(|&t| root(t) != main);
        slot_of[out] = Some(if in_place[i] {
            slot_of[main].expect("a computed tensor has a buffer")
        } else {
            allocate(out, &mut sizes, &mut free)
        });
        let mut done: Vec<usize> = node
            .inputs
            .iter()
            .map(|&t| root(t))
            .filter(|&t| last_use[t] == Some(i) && !(in_place[i] && t == main))
            .collect();
        if last_use[out].is_none() {
            done.push(out);
        }
        done.sort_unstable();
        done.dedup();
        for t in done {
            release(t, &slot_of, &mut free);
        }
    }
    for t in 0..n_tensors {
        if let Some(r) = graph.tensors[t].alias_of {
            slot_of[t] = slot_of[r.0];
        }
    }
    MemoryPlan {
        slot_of,
        sizes,
        in_place,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::Activation;

    /// x -> a -> b -> c, each `[n]` floats: elementwise nodes write over their input
    /// once nothing else reads it, but never over a graph input.
    #[test]
    fn elementwise_chains_run_in_place_but_not_over_inputs() {
        let mut g = Graph::new();
        let x = g.input("x", &[256]).unwrap();
        let a = g.activation("a", x, Activation::Relu).unwrap();
        let b = g.activation("b", a, Activation::Relu).unwrap();
        let c = g.activation("c", b, Activation::Relu).unwrap();
        g.output(c);
        let plan = plan_memory(&g);
        assert_eq!(plan.sizes, [1024, 1024]);
        assert_eq!(plan.in_place, [false, true, true]);
        let slot = |t: TensorId| plan.slot_of[t.0].unwrap();
        assert_ne!(slot(x), slot(a));
        assert_eq!([slot(b), slot(c)], [slot(a); 2]);
    }

    /// Not in place: over an input read again later, or one the other operand shares.
    #[test]
    fn an_input_read_later_or_shared_is_not_overwritten() {
        let mut g = Graph::new();
        let x = g.input("x", &[64]).unwrap();
        let a = g.activation("a", x, Activation::Relu).unwrap();
        let b = g.activation("b", a, Activation::Relu).unwrap();
        let twice = g.add("twice", b, b).unwrap();
        let sum = g.add("sum", twice, a).unwrap();
        g.output(sum);
        let plan = plan_memory(&g);
        assert_eq!(plan.in_place, [false, false, false, true]);
        let slot = |t: TensorId| plan.slot_of[t.0].unwrap();
        assert_ne!(slot(b), slot(a), "a is read by sum");
        assert_ne!(slot(twice), slot(b), "b is both operands");
        assert_eq!(slot(sum), slot(twice));
    }

    /// A tensor read again later keeps its buffer until then, an output to the end,
    /// and a reshape shares its source's.
    #[test]
    fn lifetimes_and_views_keep_their_buffers() {
        let mut g = Graph::new();
        let x = g.input("x", &[4, 64]).unwrap();
        let a = g.activation("a", x, Activation::Relu).unwrap();
        let b = g.activation("b", a, Activation::Relu).unwrap();
        let c = g.add("c", b, a).unwrap();
        let view = g.reshape("view", c, &[256]).unwrap();
        let d = g.activation("d", view, Activation::Relu).unwrap();
        g.output(b);
        g.output(d);
        let plan = plan_memory(&g);
        let slot = |t: TensorId| plan.slot_of[t.0].unwrap();
        assert_ne!(slot(a), slot(b), "a is read by c after b exists");
        assert_ne!(slot(c), slot(a));
        assert_ne!(slot(c), slot(b), "b is an output");
        assert_eq!(slot(view), slot(c));
        assert_eq!(slot(b), slot(x), "x is dead once a is computed");
        assert_eq!(
            slot(d),
            slot(c),
            "d writes over c, which nothing reads after it"
        );
        assert_eq!(plan.in_place, [false, false, false, true]);
        assert_eq!(plan.sizes.len(), 3);
    }

    /// A larger tensor grows a free buffer rather than adding one.
    #[test]
    fn a_free_buffer_grows_to_the_largest_tensor_it_holds() {
        let mut g = Graph::new();
        let x = g.input("x", &[16]).unwrap();
        let a = g.activation("a", x, Activation::Relu).unwrap();
        let wide = g.concat("wide", &[a, a, a, a], 0).unwrap();
        g.output(wide);
        let plan = plan_memory(&g);
        assert_eq!(plan.slot_of[wide.0], plan.slot_of[x.0]);
        assert_eq!(plan.sizes, [256, 64]);
    }
}
