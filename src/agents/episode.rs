//! What one episode keeps between its planning steps: each stage's own per-episode state,
//! stored by type. Created when the episode starts and dropped with it, so no state of one
//! episode can reach another (nothing is keyed by an environment's address).

use std::any::{Any, TypeId};
use std::collections::HashMap;

#[derive(Default)]
pub struct EpisodeState {
    slots: HashMap<TypeId, Box<dyn Any>>,
}

impl EpisodeState {
    pub fn insert<T: Any>(&mut self, value: T) {
        self.slots.insert(TypeId::of::<T>(), Box::new(value));
    }

    pub fn get<T: Any>(&self) -> Option<&T> {
        self.slots.get(&TypeId::of::<T>()).and_then(|b| b.downcast_ref())
    }

    pub fn get_mut<T: Any>(&mut self) -> Option<&mut T> {
        self.slots.get_mut(&TypeId::of::<T>()).and_then(|b| b.downcast_mut())
    }

    pub fn remove<T: Any>(&mut self) -> Option<T> {
        self.slots.remove(&TypeId::of::<T>()).and_then(|b| b.downcast().ok()).map(|b| *b)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slots_by_type() {
        let mut s = EpisodeState::default();
        s.insert(3usize);
        s.insert(String::from("a"));
        *s.get_mut::<usize>().unwrap() += 1;
        assert_eq!(s.get::<usize>(), Some(&4));
        assert_eq!(s.remove::<String>().as_deref(), Some("a"));
        assert!(s.get::<String>().is_none() && s.get::<u8>().is_none());
    }
}
