//! The Cityscapes class table: label ids (as stored in `*_labelIds.png` and
//! KITTI's `semantic/`), the 19 train ids, class names and the palette.

use std::path::Path;

use super::DataError;

/// Number of train classes.
pub const NUM_CLASSES: usize = 19;
/// The train id of pixels that are not scored.
pub const IGNORE: u8 = 255;
/// The largest valid Cityscapes label id (bicycle).
pub const MAX_LABEL_ID: u8 = 33;

/// Cityscapes label ids used by the generator.
pub mod id {
    pub const UNLABELED: u8 = 0;
    pub const ROAD: u8 = 7;
    pub const SIDEWALK: u8 = 8;
    pub const BUILDING: u8 = 11;
    pub const WALL: u8 = 12;
    pub const FENCE: u8 = 13;
    pub const POLE: u8 = 17;
    pub const TRAFFIC_LIGHT: u8 = 19;
    pub const TRAFFIC_SIGN: u8 = 20;
    pub const VEGETATION: u8 = 21;
    pub const TERRAIN: u8 = 22;
    pub const SKY: u8 = 23;
    pub const PERSON: u8 = 24;
    pub const RIDER: u8 = 25;
    pub const CAR: u8 = 26;
    pub const TRUCK: u8 = 27;
    pub const BUS: u8 = 28;
    pub const TRAIN: u8 = 31;
    pub const MOTORCYCLE: u8 = 32;
    pub const BICYCLE: u8 = 33;
}

/// Label id → train id, for ids 0..=33 (every other id maps to 255).
const TO_TRAIN: [u8; MAX_LABEL_ID as usize + 1] = [
    255, 255, 255, 255, 255, 255, 255, // 0..=6: unlabeled .. ground
    0,   // 7 road
    1,   // 8 sidewalk
    255, // 9 parking
    255, // 10 rail track
    2,   // 11 building
    3,   // 12 wall
    4,   // 13 fence
    255, 255, 255, // 14 guard rail, 15 bridge, 16 tunnel
    5,   // 17 pole
    255, // 18 polegroup
    6,   // 19 traffic light
    7,   // 20 traffic sign
    8,   // 21 vegetation
    9,   // 22 terrain
    10,  // 23 sky
    11,  // 24 person
    12,  // 25 rider
    13,  // 26 car
    14,  // 27 truck
    15,  // 28 bus
    255, 255, // 29 caravan, 30 trailer
    16,  // 31 train
    17,  // 32 motorcycle
    18,  // 33 bicycle
];

/// Names of the 19 train classes, by train id.
pub const CLASS_NAMES: [&str; NUM_CLASSES] = [
    "road",
    "sidewalk",
    "building",
    "wall",
    "fence",
    "pole",
    "traffic light",
    "traffic sign",
    "vegetation",
    "terrain",
    "sky",
    "person",
    "rider",
    "car",
    "truck",
    "bus",
    "train",
    "motorcycle",
    "bicycle",
];

/// The Cityscapes palette, by train id.
pub const PALETTE: [[u8; 3]; NUM_CLASSES] = [
    [128, 64, 128],
    [244, 35, 232],
    [70, 70, 70],
    [102, 102, 156],
    [190, 153, 153],
    [153, 153, 153],
    [250, 170, 30],
    [220, 220, 0],
    [107, 142, 35],
    [152, 251, 152],
    [70, 130, 180],
    [220, 20, 60],
    [255, 0, 0],
    [0, 0, 142],
    [0, 0, 70],
    [0, 60, 100],
    [0, 80, 100],
    [0, 0, 230],
    [119, 11, 32],
];

/// Colour for a train id (ignored pixels are black).
pub fn train_id_color(train_id: u8) -> [u8; 3] {
    PALETTE.get(train_id as usize).copied().unwrap_or([0, 0, 0])
}

/// Maps one label id to its train id; `None` when the id is out of range
/// (ids 34..=254). Id 255 (license plate's −1 as stored in uint8) maps to 255.
pub fn label_to_train(id: u8) -> Option<u8> {
    if id == 255 {
        Some(IGNORE)
    } else {
        TO_TRAIN.get(id as usize).copied()
    }
}

/// Maps a whole label-id map to train ids; the first id out of range gives an
/// error naming `path` and the pixel.
pub fn map_label_ids(ids: &[u8], width: usize, path: &Path) -> Result<Vec<u8>, DataError> {
    let mut out = Vec::with_capacity(ids.len());
    for (i, &v) in ids.iter().enumerate() {
        match label_to_train(v) {
            Some(t) => out.push(t),
            None => {
                return Err(DataError::LabelOutOfRange {
                    path: path.to_path_buf(),
                    id: v,
                    x: i % width.max(1),
                    y: i / width.max(1),
                })
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_matches_spec() {
        let pairs = [
            (7, 0),
            (8, 1),
            (11, 2),
            (12, 3),
            (13, 4),
            (17, 5),
            (19, 6),
            (20, 7),
            (21, 8),
            (22, 9),
            (23, 10),
            (24, 11),
            (25, 12),
            (26, 13),
            (27, 14),
            (28, 15),
            (31, 16),
            (32, 17),
            (33, 18),
        ];
        for (id, t) in pairs {
            assert_eq!(label_to_train(id), Some(t), "id {id}");
        }
        let mapped: usize = (0..=33u8)
            .filter(|&i| label_to_train(i) != Some(IGNORE))
            .count();
        assert_eq!(mapped, NUM_CLASSES);
        assert_eq!(label_to_train(0), Some(255));
        assert_eq!(label_to_train(255), Some(255));
        assert_eq!(label_to_train(34), None);
        assert_eq!(label_to_train(200), None);
    }
}
