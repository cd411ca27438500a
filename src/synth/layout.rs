//! The procedural scene description that `vln synth` generates and renders. It never leaves
//! the generator: captures store what an agent can observe (navigability, lattice
//! observations), not this geometry.

use serde::{Deserialize, Serialize};

/// Axis-aligned box in world coordinates (metres, y up).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Aabb {
    pub min: [f64; 3],
    pub max: [f64; 3],
}

impl Aabb {
    pub fn center(&self) -> [f64; 3] {
        [0.5 * (self.min[0] + self.max[0]), 0.5 * (self.min[1] + self.max[1]), 0.5 * (self.min[2] + self.max[2])]
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RoomKind {
    Bedroom,
    Kitchen,
    LivingRoom,
    Bathroom,
    Hallway,
    Office,
    DiningRoom,
}

impl RoomKind {
    /// Every kind, in the order training labels number them.
    pub const ALL: [RoomKind; 7] = [RoomKind::Bedroom, RoomKind::Kitchen, RoomKind::LivingRoom, RoomKind::Bathroom, RoomKind::Hallway, RoomKind::Office, RoomKind::DiningRoom];

    /// The room's name as instructions say it ("living room").
    pub fn phrase(self) -> &'static str {
        match self {
            RoomKind::Bedroom => "bedroom",
            RoomKind::Kitchen => "kitchen",
            RoomKind::LivingRoom => "living room",
            RoomKind::Bathroom => "bathroom",
            RoomKind::Hallway => "hallway",
            RoomKind::Office => "office",
            RoomKind::DiningRoom => "dining room",
        }
    }
}

/// A rectangular room on the x-z plane; walls lie on its boundary.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Room {
    pub id: usize,
    pub kind: RoomKind,
    /// (x, z) of the room's interior corners.
    pub min: [f64; 2],
    pub max: [f64; 2],
    /// Floor and wall base colours (linear RGB 0..1), so rooms look different.
    pub floor_rgb: [f32; 3],
    pub wall_rgb: [f32; 3],
}

impl Room {
    pub fn contains(&self, x: f64, z: f64) -> bool {
        x >= self.min[0] && x <= self.max[0] && z >= self.min[1] && z <= self.max[1]
    }
}

/// An opening in the wall between two rooms.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Door {
    pub rooms: [usize; 2],
    /// (x, z) of the doorway's centre.
    pub center: [f64; 2],
    pub width: f64,
}

/// A named colour of the synthetic world.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Colour {
    pub name: String,
    pub rgb: [f32; 3],
}

/// A piece of furniture: one or more boxes of a named class and colour.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Object {
    pub id: usize,
    /// Class name as instructions and landmark annotations use it ("coffee table").
    pub class: String,
    pub colour: Colour,
    pub room: usize,
    /// Objects placed together (bed, pillows, wardrobe) share a group id.
    pub group: usize,
    pub parts: Vec<Aabb>,
}

impl Object {
    pub fn bounds(&self) -> Aabb {
        let mut b = self.parts[0];
        for p in &self.parts[1..] {
            for k in 0..3 {
                b.min[k] = b.min[k].min(p.min[k]);
                b.max[k] = b.max[k].max(p.max[k]);
            }
        }
        b
    }

    /// "red sofa"
    pub fn phrase(&self) -> String {
        format!("{} {}", self.colour.name, self.class)
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SceneLayout {
    pub scene_id: String,
    pub seed: u64,
    pub floor_y: f64,
    pub ceiling_height: f64,
    /// (x, z) bounds of the apartment's outer walls.
    pub bounds_min: [f64; 2],
    pub bounds_max: [f64; 2],
    pub rooms: Vec<Room>,
    pub doors: Vec<Door>,
    /// Wall segments as boxes (doorways already cut out).
    pub walls: Vec<Aabb>,
    pub objects: Vec<Object>,
}

impl SceneLayout {
    pub fn room_at(&self, x: f64, z: f64) -> Option<&Room> {
        self.rooms.iter().find(|r| r.contains(x, z))
    }
}
