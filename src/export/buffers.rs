//! The binary buffer of a `.glb` under construction, with one buffer view per accessor.

use serde_json::{Value, json};

/// Binary buffer under construction, with one buffer view per accessor.
#[derive(Default)]
pub(super) struct Buffers {
    pub bin: Vec<u8>,
    pub views: Vec<Value>,
    pub accessors: Vec<Value>,
}

impl Buffers {
    fn push(&mut self, bytes: &[u8], target: u32) -> usize {
        while !self.bin.len().is_multiple_of(4) {
            self.bin.push(0);
        }
        self.views.push(json!({
            "buffer": 0, "byteOffset": self.bin.len(), "byteLength": bytes.len(), "target": target
        }));
        self.bin.extend_from_slice(bytes);
        self.views.len() - 1
    }

    /// A buffer view for non-vertex data (an image).
    pub(super) fn push_data(&mut self, bytes: &[u8]) -> usize {
        let view = self.push(bytes, 0);
        self.views[view]
            .as_object_mut()
            .expect("a view is an object")
            .remove("target");
        view
    }

    pub(super) fn vec_accessor<const N: usize>(
        &mut self,
        data: &[[f32; N]],
        kind: &str,
        bounds: bool,
    ) -> usize {
        let view = self.push(bytemuck::cast_slice(data), 34962);
        let mut accessor = json!({
            "bufferView": view, "componentType": 5126, "count": data.len(), "type": kind
        });
        if bounds {
            let mut lo = [f32::INFINITY; N];
            let mut hi = [f32::NEG_INFINITY; N];
            for v in data {
                for k in 0..N {
                    lo[k] = lo[k].min(v[k]);
                    hi[k] = hi[k].max(v[k]);
                }
            }
            accessor["min"] = json!(lo.to_vec());
            accessor["max"] = json!(hi.to_vec());
        }
        self.accessors.push(accessor);
        self.accessors.len() - 1
    }

    pub(super) fn index_accessor(&mut self, indices: &[u32]) -> usize {
        let view = self.push(bytemuck::cast_slice(indices), 34963);
        self.accessors.push(json!({
            "bufferView": view, "componentType": 5125, "count": indices.len(), "type": "SCALAR"
        }));
        self.accessors.len() - 1
    }
}
