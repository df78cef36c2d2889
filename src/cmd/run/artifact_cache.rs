//! The compiled artifacts of the CEGIS loop's rounds, each built once.

use std::cell::{Cell, RefCell};
use std::rc::Rc;
use std::time::Instant;

use symbolic::artifact::CompiledArtifact;
use symbolic::model::Model;
use symbolic::plant::{ControlLaw, PlantIr};

/// The compiled artifacts of the loop's rounds (the round's model with the
/// plant and law), so a round builds its artifact once for both searches
/// and the shipped round's is not built again after the loop.
#[derive(Default)]
pub(super) struct ArtifactCache {
    built: RefCell<Vec<(Model, Rc<CompiledArtifact>)>>,
    /// Seconds spent building them.
    pub(super) seconds: Cell<f64>,
}

impl ArtifactCache {
    /// Whether `a` and `b` give the same artifact (it reads only these parts).
    fn same(a: &Model, b: &Model) -> bool {
        a.encoder == b.encoder && a.clf == b.clf && a.lifted == b.lifted && a.system == b.system
    }

    /// The artifact of `m`, built once.
    pub(super) fn get(&self, m: &Model, plant: &PlantIr, law: ControlLaw) -> Rc<CompiledArtifact> {
        if let Some(a) = self.find(m) {
            return a;
        }
        let t = Instant::now();
        let art = Rc::new(
            CompiledArtifact::build(m, Some(plant), law)
                .expect("the spec's plant fits its own model"),
        );
        self.seconds
            .set(self.seconds.get() + t.elapsed().as_secs_f64());
        self.built.borrow_mut().push((m.clone(), art.clone()));
        art
    }

    /// The artifact of `m` if it was built.
    pub(super) fn find(&self, m: &Model) -> Option<Rc<CompiledArtifact>> {
        self.built
            .borrow()
            .iter()
            .find(|(k, _)| Self::same(k, m))
            .map(|(_, a)| a.clone())
    }
}
