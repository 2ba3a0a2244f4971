//! A small orbit-and-fly camera controller for the demos (the crate itself imposes none).
//!
//! Left drag orbits around the focus, right or middle drag pans, the wheel zooms, WASD moves
//! the focus (Q/E down/up, Shift faster), F returns to the starting view. Input egui is using
//! is left alone.

use bevy::input::mouse::{AccumulatedMouseMotion, AccumulatedMouseScroll, MouseScrollUnit};
use bevy::prelude::*;
use bevy_egui::input::EguiWantsInput;

/// The keys and buttons, for the panel's help section.
pub const HELP: [(&str, &str); 5] = [
    ("Left drag", "orbit"),
    ("Right / middle drag", "pan"),
    ("Wheel", "zoom"),
    ("W A S D, Q E", "move (Shift: faster)"),
    ("F", "back to the starting view"),
];

/// Orbits the camera it sits on around `focus` at `distance`.
#[derive(Component, Clone, Copy, Debug)]
pub struct OrbitCamera {
    pub focus: Vec3,
    pub distance: f32,
    pub yaw: f32,
    pub pitch: f32,
    home: (Vec3, f32, f32, f32),
}

impl OrbitCamera {
    /// The controller that reproduces `transform` while looking at `focus`.
    pub fn looking_at(transform: &Transform, focus: Vec3) -> Self {
        let offset = transform.translation - focus;
        let distance = offset.length().max(1e-3);
        let yaw = offset.x.atan2(offset.z);
        let pitch = (offset.y / distance).clamp(-1.0, 1.0).asin();
        Self {
            focus,
            distance,
            yaw,
            pitch,
            home: (focus, distance, yaw, pitch),
        }
    }

    fn transform(&self) -> Transform {
        let offset = Vec3::new(
            self.pitch.cos() * self.yaw.sin(),
            self.pitch.sin(),
            self.pitch.cos() * self.yaw.cos(),
        ) * self.distance;
        Transform::from_translation(self.focus + offset).looking_at(self.focus, Vec3::Y)
    }
}

pub struct OrbitCameraPlugin;

impl Plugin for OrbitCameraPlugin {
    fn build(&self, app: &mut App) {
        app.add_systems(Update, orbit);
    }
}

#[allow(clippy::too_many_arguments)]
fn orbit(
    buttons: Res<ButtonInput<MouseButton>>,
    keys: Res<ButtonInput<KeyCode>>,
    motion: Res<AccumulatedMouseMotion>,
    scroll: Res<AccumulatedMouseScroll>,
    egui: Option<Res<EguiWantsInput>>,
    time: Res<Time>,
    mut cameras: Query<(&mut OrbitCamera, &mut Transform)>,
) {
    let pointer_free = egui.as_ref().is_none_or(|e| !e.wants_any_pointer_input());
    let keys_free = egui.as_ref().is_none_or(|e| !e.wants_any_keyboard_input());
    for (mut orbit, mut transform) in &mut cameras {
        let mut o = *orbit;
        if pointer_free {
            let d = motion.delta;
            if buttons.pressed(MouseButton::Left) {
                o.yaw -= d.x * 0.005;
                o.pitch = (o.pitch + d.y * 0.005).clamp(-1.55, 1.55);
            }
            if buttons.pressed(MouseButton::Right) || buttons.pressed(MouseButton::Middle) {
                let t = o.transform();
                let scale = o.distance * 0.0015;
                o.focus += (-t.right() * d.x + t.up() * d.y) * scale;
            }
            let lines = match scroll.unit {
                MouseScrollUnit::Line => scroll.delta.y,
                MouseScrollUnit::Pixel => scroll.delta.y / 40.0,
            };
            if lines != 0.0 {
                o.distance = (o.distance * 0.88f32.powf(lines)).max(1e-3);
            }
        }
        if keys_free {
            let t = o.transform();
            let forward = Vec3::new(t.forward().x, 0.0, t.forward().z).normalize_or_zero();
            let right = Vec3::new(t.right().x, 0.0, t.right().z).normalize_or_zero();
            let mut step = Vec3::ZERO;
            for (key, dir) in [
                (KeyCode::KeyW, forward),
                (KeyCode::KeyS, -forward),
                (KeyCode::KeyD, right),
                (KeyCode::KeyA, -right),
                (KeyCode::KeyE, Vec3::Y),
                (KeyCode::KeyQ, -Vec3::Y),
            ] {
                if keys.pressed(key) {
                    step += dir;
                }
            }
            let fast = keys.pressed(KeyCode::ShiftLeft) || keys.pressed(KeyCode::ShiftRight);
            let speed = o.distance * if fast { 2.4 } else { 0.8 };
            o.focus += step * speed * time.delta_secs();
            if keys.just_pressed(KeyCode::KeyF) {
                (o.focus, o.distance, o.yaw, o.pitch) = o.home;
            }
        }
        if (o.focus, o.distance, o.yaw, o.pitch)
            != (orbit.focus, orbit.distance, orbit.yaw, orbit.pitch)
        {
            *orbit = o;
            *transform = o.transform();
        }
    }
}
