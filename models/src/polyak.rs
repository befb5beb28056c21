//! Polyak (soft) target updates: target ← (1 − τ)·target + τ·online, parameter by parameter.
//!
//! burn 0.22 has no helper for this. Targets are made with `online.valid()`, which keeps the
//! `ParamId`s, so parameters are matched by id; online values are taken `without_autodiff()`,
//! so the targets stay plain, graph-free modules that never receive gradients.

use std::collections::HashMap;

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param, ParamId};
use burn::prelude::*;

struct Collect(HashMap<ParamId, Tensor<1>>);

impl ModuleVisitor for Collect {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let t = param.val().without_autodiff();
        let n = t.shape().num_elements();
        self.0.insert(param.id, t.reshape([n]));
    }
}

struct Blend {
    online: HashMap<ParamId, Tensor<1>>,
    tau: f64,
}

impl ModuleMapper for Blend {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let src = self.online.remove(&param.id).expect("target and online share ParamIds (target = online.valid())");
        let tau = self.tau;
        param.map(move |t| {
            let dims = t.dims();
            t.mul_scalar(1.0 - tau) + src.reshape(dims).mul_scalar(tau)
        })
    }
}

/// Moves `target` a fraction `tau` of the way towards `online`.
pub fn polyak<M: Module>(target: M, online: &M, tau: f64) -> M {
    let mut collect = Collect(HashMap::new());
    online.visit(&mut collect);
    target.map(&mut Blend { online: collect.0, tau })
}

/// Every float parameter of a module, flattened and concatenated in visiting order (for tests
/// and checksums).
pub fn flat_params<M: Module>(module: &M) -> Vec<f32> {
    struct Flat(Vec<f32>);
    impl ModuleVisitor for Flat {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            let t = param.val().without_autodiff();
            self.0.extend(t.into_data().try_into_vec::<f32>().expect("f32 parameters"));
        }
    }
    let mut flat = Flat(Vec::new());
    module.visit(&mut flat);
    flat.0
}

/// Whether any float parameter of the module lives on an autodiff device or requires a gradient.
pub fn any_grad<M: Module>(module: &M) -> bool {
    struct Any(bool);
    impl ModuleVisitor for Any {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            let t = param.val();
            self.0 |= t.is_autodiff() || t.is_require_grad();
        }
    }
    let mut any = Any(false);
    module.visit(&mut any);
    any.0
}
