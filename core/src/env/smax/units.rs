//! SMAX's unit types, map and timing constants, and the two scenarios ported here.
//!
//! Every number is JaxMARL's (`jaxmarl/environments/smax/smax_env.py`, `SMAX.__init__`
//! defaults, jaxmarl 0.2.0); docs/ENVIRONMENTS.md lists them with the cross-check.

/// Map width (x runs over `[0, MAP_WIDTH]`).
pub const MAP_WIDTH: f32 = 32.0;
/// Map height (y runs over `[0, MAP_HEIGHT]`).
pub const MAP_HEIGHT: f32 = 32.0;
/// World (physics) steps per env step.
pub const WORLD_STEPS_PER_ENV_STEP: usize = 8;
/// Seconds of game time per world step.
pub const TIME_PER_STEP: f32 = 1.0 / 16.0;
/// Movement actions: 0 up (+y), 1 right (+x), 2 down (−y), 3 left (−x), 4 stop. Attack actions
/// follow, one per unit of the other team.
pub const NUM_MOVEMENT_ACTIONS: usize = 5;
/// The stop action (also the no-op of a dead unit); defined beside the other action ids in
/// `env::spec`.
pub const STOP: u8 = crate::env::spec::SMAX_STOP;
/// Most units (both teams) of any scenario here (5m_vs_6m); fixed-size per-env arrays use it.
pub const MAX_UNITS: usize = 11;
/// Spawn centres as fractions of the map: team 0 at `(W/4, H/2)`, team 1 at `(3W/4, H/2)`.
pub const SPAWN_X_FRACTION: [f32; 2] = [0.25, 0.75];
/// Each spawn coordinate is the team's centre plus a uniform offset in `[−SPAWN_NOISE, SPAWN_NOISE)`.
pub const SPAWN_NOISE: f32 = 2.0;
/// Number of unit types SMAX knows (the one-hot type bits of every observation).
pub const NUM_UNIT_TYPES: usize = 6;

/// A StarCraft unit type with SMAX's stats.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum UnitType {
    /// Terran marine (type id 0).
    Marine = 0,
    /// Terran marauder (1).
    Marauder = 1,
    /// Protoss stalker (2).
    Stalker = 2,
    /// Protoss zealot (3).
    Zealot = 3,
    /// Zerg zergling (4).
    Zergling = 4,
    /// Zerg hydralisk (5).
    Hydralisk = 5,
}

/// Stats of one unit type (SMAX's `unit_type_*` arrays).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UnitStats {
    /// Speed in map units per second.
    pub velocity: f32,
    /// Damage of one attack.
    pub attack: f32,
    /// An attack reaches units strictly closer than this.
    pub attack_range: f32,
    /// A unit observes units strictly closer than this.
    pub sight_range: f32,
    /// Radius of the unit's disc (collisions, rendering).
    pub radius: f32,
    /// Health at spawn (SMAX folds shields into health).
    pub health: f32,
    /// Seconds between attacks (before the random deviation).
    pub weapon_cooldown: f32,
}

impl UnitType {
    /// SMAX's stats of this type.
    pub const fn stats(self) -> UnitStats {
        // velocity, attack, attack range, sight range, radius, health, weapon cooldown
        let (velocity, attack, attack_range, sight_range, radius, health, weapon_cooldown) =
            match self {
                UnitType::Marine => (3.15, 9.0, 5.0, 9.0, 0.375, 45.0, 0.61),
                UnitType::Marauder => (2.25, 10.0, 6.0, 10.0, 0.5625, 125.0, 1.07),
                UnitType::Stalker => (4.13, 13.0, 6.0, 10.0, 0.625, 160.0, 1.87),
                UnitType::Zealot => (3.15, 8.0, 2.0, 9.0, 0.5, 150.0, 0.86),
                UnitType::Zergling => (4.13, 5.0, 2.0, 8.0, 0.375, 35.0, 0.5),
                UnitType::Hydralisk => (3.15, 12.0, 5.0, 9.0, 0.625, 80.0, 0.59),
            };
        UnitStats {
            velocity,
            attack,
            attack_range,
            sight_range,
            radius,
            health,
            weapon_cooldown,
        }
    }

    /// SMAX's type id (the index of the type's one-hot bit).
    pub const fn id(self) -> usize {
        self as usize
    }

    /// One-letter shorthand (SMAX's `unit_type_shorthands`).
    pub const fn shorthand(self) -> char {
        match self {
            UnitType::Marine => 'm',
            UnitType::Marauder => 'M',
            UnitType::Stalker => 's',
            UnitType::Zealot => 'Z',
            UnitType::Zergling => 'z',
            UnitType::Hydralisk => 'h',
        }
    }
}

/// One SMAX map: the unit types of the allies (the learning agents, team 0) and of the
/// enemies (team 1, driven by the heuristic).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SmaxMap {
    /// Scenario name in this project.
    pub name: &'static str,
    /// SMAX's map name.
    pub smax_name: &'static str,
    /// Types of the allies, unit indices `0..allies.len()`.
    pub allies: &'static [UnitType],
    /// Types of the enemies, unit indices `allies.len()..`.
    pub enemies: &'static [UnitType],
}

/// `smax-5m_vs_6m`: 5 marines against 6 (SMAX's built-in `5m_vs_6m`).
pub const MAP_5M_VS_6M: SmaxMap = SmaxMap {
    name: "smax-5m_vs_6m",
    smax_name: "5m_vs_6m",
    allies: &[UnitType::Marine; 5],
    enemies: &[UnitType::Marine; 6],
};

/// `smax-3s_vs_4z`: 3 stalkers against 4 zealots (SMAC's 3s_vs_4z, built as a SMAX `Scenario`
/// with unit types `[2, 2, 2, 3, 3, 3, 3]`; SMAX ships 3s_vs_5z, not this one).
pub const MAP_3S_VS_4Z: SmaxMap = SmaxMap {
    name: "smax-3s_vs_4z",
    smax_name: "3s_vs_4z",
    allies: &[UnitType::Stalker; 3],
    enemies: &[UnitType::Zealot; 4],
};

/// The SMAX scenarios, in the paper's order.
pub const SMAX_MAPS: [SmaxMap; 2] = [MAP_5M_VS_6M, MAP_3S_VS_4Z];

impl SmaxMap {
    /// The map called `name` (`smax-5m_vs_6m`, `smax-3s_vs_4z`).
    pub fn by_name(name: &str) -> Option<SmaxMap> {
        SMAX_MAPS.into_iter().find(|m| m.name == name)
    }

    /// Allies plus enemies.
    pub fn num_units(&self) -> usize {
        self.allies.len() + self.enemies.len()
    }

    /// Type of unit `u` (allies first).
    pub fn unit_type(&self, u: usize) -> UnitType {
        if u < self.allies.len() {
            self.allies[u]
        } else {
            self.enemies[u - self.allies.len()]
        }
    }

    /// Actions of an ally: the movement actions and one attack per enemy.
    pub fn num_ally_actions(&self) -> usize {
        NUM_MOVEMENT_ACTIONS + self.enemies.len()
    }

    /// Actions of an enemy: the movement actions and one attack per ally.
    pub fn num_enemy_actions(&self) -> usize {
        NUM_MOVEMENT_ACTIONS + self.allies.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn maps_have_smax_unit_counts_and_action_counts() {
        assert_eq!(MAP_5M_VS_6M.num_units(), 11);
        assert_eq!(MAP_5M_VS_6M.num_ally_actions(), 11);
        assert_eq!(MAP_3S_VS_4Z.num_ally_actions(), 9);
        assert_eq!(MAP_3S_VS_4Z.unit_type(5), UnitType::Zealot);
        assert!(SMAX_MAPS.iter().all(|m| m.num_units() <= MAX_UNITS));
        assert_eq!(SmaxMap::by_name("smax-3s_vs_4z"), Some(MAP_3S_VS_4Z));
        assert_eq!(UnitType::Stalker.stats().health, 160.0);
        assert_eq!(UnitType::Zealot.id(), 3);
    }
}
