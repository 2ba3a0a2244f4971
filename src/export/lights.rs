//! Lights and the camera for the glTF: point, spot and directional lights as
//! `KHR_lights_punctual` in the units Bevy's loader converts back, their radius and sun disc in
//! the extras, and the first active perspective `Camera3d`.

use super::meshes::matrix;
use super::{Document, EXTRAS_KEY};
use bevy::camera::{Camera, Camera3d, Projection};
use bevy::light::{DirectionalLight, PointLight, RectLight, SpotLight};
use bevy::prelude::*;
use serde_json::{Value, json};

/// A light's colour as Bevy's glTF loader reads it back: `Color::srgb_from_array`, sRGB-encoded
/// (the glTF spec says linear; the round trip through Bevy is what has to hold).
fn srgb3(c: Color) -> [f32; 3] {
    let c = c.to_srgba();
    [c.red, c.green, c.blue]
}

/// The glTF `range` of a point or spot light. Bevy's loader reads an absent range as 20 m, its
/// default; glTF has no way to say "no range" to it.
fn light_range(light: &mut Value, range: f32, entity: Entity, skipped: &mut Vec<String>) {
    if range > 0.0 && range.is_finite() {
        if range != 20.0 {
            light["range"] = json!(range);
        }
    } else {
        skipped.push(format!(
            "light {entity}: range {range} (Bevy's loader reads the missing range as 20)"
        ));
    }
}

/// Adds every visible point, spot and directional light, in entity order; rect lights, which
/// glTF cannot hold, are named in the report.
pub(super) fn export_lights(world: &mut World, doc: &mut Document) {
    // Lights: Bevy's loader multiplies point and spot intensities (candela) by 4π to get lumens.
    let four_pi = 4.0 * std::f32::consts::PI;
    let mut light_query = world.query::<(
        Entity,
        &GlobalTransform,
        Option<&InheritedVisibility>,
        Option<&PointLight>,
        Option<&SpotLight>,
        Option<&DirectionalLight>,
        Option<&crate::settings::SunDisc>,
    )>();
    // Hidden lights are not traced, so they are not exported either.
    let mut found: Vec<_> = light_query
        .iter(world)
        .filter(|(_, _, v, p, s, d, _)| {
            v.is_none_or(|v| v.get()) && (p.is_some() || s.is_some() || d.is_some())
        })
        .map(|(e, t, _, p, s, d, disc)| (e, *t, p.cloned(), s.cloned(), d.cloned(), disc.copied()))
        .collect();
    found.sort_by_key(|(e, ..)| *e);
    for (entity, transform, point, spot, directional, disc) in found {
        let light = if let Some(p) = point {
            let mut light = json!({ "type": "point", "color": srgb3(p.color), "intensity": p.intensity / four_pi });
            light_range(&mut light, p.range, entity, &mut doc.report.skipped);
            if p.radius > 0.0 {
                light["extras"] = json!({ EXTRAS_KEY: { "radius": p.radius } });
            }
            light
        } else if let Some(s) = spot {
            let mut light = json!({ "type": "spot", "color": srgb3(s.color), "intensity": s.intensity / four_pi,
                    "spot": { "innerConeAngle": s.inner_angle, "outerConeAngle": s.outer_angle } });
            light_range(&mut light, s.range, entity, &mut doc.report.skipped);
            // Bevy's loader takes a spot light's radius from its range; the extras undo that.
            if s.radius > 0.0 || light.get("range").is_some() {
                light["extras"] = json!({ EXTRAS_KEY: { "radius": s.radius.max(0.0) } });
            }
            light
        } else {
            let d = directional.expect("filtered above");
            let mut light = json!({ "type": "directional", "color": srgb3(d.color), "intensity": d.illuminance });
            // glTF lights are points; the disc travels in the extras, as a sphere's radius does.
            if let Some(disc) = disc {
                light["extras"] =
                    json!({ EXTRAS_KEY: { "sun_disc_angular_diameter": disc.angular_diameter } });
            }
            light
        };
        doc.lights.push(light);
        doc.nodes.push(json!({
            "name": format!("light {}", doc.report.lights), "matrix": matrix(&transform),
            "extensions": { "KHR_lights_punctual": { "light": doc.lights.len() - 1 } }
        }));
        doc.report.lights += 1;
    }
    report_rect_lights(world, doc);
}

/// Names each visible `RectLight` in the report.
fn report_rect_lights(world: &mut World, doc: &mut Document) {
    // KHR_lights_punctual has no area lights; an emissive quad would show to the camera, which
    // a RectLight does not, so these are reported rather than changed into something else.
    let mut rects = world.query::<(Entity, &RectLight, Option<&InheritedVisibility>)>();
    let mut rect_entities: Vec<Entity> = rects
        .iter(world)
        .filter(|(_, _, v)| v.is_none_or(|v| v.get()))
        .map(|(e, ..)| e)
        .collect();
    rect_entities.sort();
    for entity in rect_entities {
        doc.report.skipped.push(format!(
            "RectLight {entity}: glTF's KHR_lights_punctual has no area lights"
        ));
    }
}

/// Adds the first active perspective `Camera3d`.
pub(super) fn export_camera(world: &mut World, doc: &mut Document) {
    let mut camera_query =
        world.query_filtered::<(&GlobalTransform, &Projection, &Camera), With<Camera3d>>();
    if let Some((transform, projection, camera)) = camera_query
        .iter(world)
        .find(|(_, p, c)| c.is_active && matches!(p, Projection::Perspective(_)))
    {
        let Projection::Perspective(p) = projection else {
            unreachable!()
        };
        let aspect = camera
            .logical_viewport_size()
            .map_or(p.aspect_ratio, |s| s.x / s.y);
        doc.cameras.push(json!({ "type": "perspective", "perspective": { "yfov": p.fov, "znear": p.near, "zfar": p.far, "aspectRatio": aspect } }));
        doc.nodes
            .push(json!({ "name": "camera", "camera": 0, "matrix": matrix(transform) }));
        doc.report.camera = true;
    }
}
