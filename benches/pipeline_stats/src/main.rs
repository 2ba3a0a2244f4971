//! What a GPU's compiler made of a compute shader: registers per thread, local and shared memory,
//! as the Vulkan driver reports them (`VK_KHR_pipeline_executable_properties`). Registers decide
//! how many warps an SM keeps resident, and so how well a latency-bound traversal hides its
//! loads; docs/notes/optimisation.md ("Where the gap was") has what was seen on an H100.
//!
//! ```text
//! pipeline_stats dump [--shaders DIR] --out DIR --tag T [--def NAME=U32 | --def NAME]...
//!     [--override NAME=FILE.wgsl]... ENTRY...
//! pipeline_stats stats [--ir DIR] FILE.spv...
//! ```
//!
//! `dump` composes the crate's WGSL with naga_oil, as Bevy does, and writes one SPIR-V module per
//! compute entry point of each ENTRY file (`ray_bench`, `wavefront`, ...), named
//! `<entry point>_<tag>.spv`, with the options wgpu-hal's Vulkan backend uses for the trusted
//! modules Bevy creates (no bounds checks, no loop bounding). The defs are the scene features'
//! (`SceneFeatures::shader_defs`: `BLAS_STACK_SIZE`, `TLAS_STACK_SIZE`, `ALPHA`, ...), plus
//! `WAVEFRONT` for the wavefront kernels. `--override` replaces one of the crate's shaders.
//!
//! `stats` creates each module's compute entry points as pipelines on the first discrete GPU (or
//! the first device), with a layout reflected from the SPIR-V, and prints the driver's
//! statistics; `--ir` writes whatever internal representations it gives. Any SPIR-V works (other
//! compilers' too). NVIDIA's "Local Memory Size" carries a flag in bit 36; the bytes are the low
//! bits.

use ash::vk;
use naga_oil::compose::{ComposableModuleDescriptor, Composer, NagaModuleDescriptor, ShaderDefValue};
use std::collections::{BTreeMap, HashMap};
use std::ffi::CString;

const LIBRARIES: &[&str] = &[
    "types", "rng", "sampling", "scene_bindings", "bsdf", "textures", "bvh", "surface", "lights",
    "environment", "path",
];

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match args.first().map(String::as_str) {
        Some("dump") => dump(&args[1..]),
        Some("stats") => stats(&args[1..]),
        _ => {
            eprintln!("usage: pipeline_stats dump|stats ... (see the source's first lines)");
            std::process::exit(2);
        }
    }
}

fn dump(args: &[String]) {
    let mut shaders = format!("{}/../../src/shaders", env!("CARGO_MANIFEST_DIR"));
    let mut out = String::new();
    let mut tag = String::from("x");
    let mut defs: HashMap<String, ShaderDefValue> = HashMap::new();
    let mut overrides: HashMap<String, String> = HashMap::new();
    let mut entries = Vec::new();
    let mut i = 0;
    while i < args.len() {
        let a = &args[i];
        let mut next = || {
            i += 1;
            args[i].clone()
        };
        match a.as_str() {
            "--shaders" => shaders = next(),
            "--out" => out = next(),
            "--tag" => tag = next(),
            "--def" => {
                let v = next();
                match v.split_once('=') {
                    Some((k, n)) => defs.insert(k.into(), ShaderDefValue::UInt(n.parse().unwrap())),
                    None => defs.insert(v, ShaderDefValue::Bool(true)),
                };
            }
            "--override" => {
                let v = next();
                let (k, f) = v.split_once('=').unwrap();
                overrides.insert(k.trim_end_matches(".wgsl").into(), f.into());
            }
            _ => entries.push(a.clone()),
        }
        i += 1;
    }
    let source = |name: &str| {
        let path = overrides
            .get(name)
            .cloned()
            .unwrap_or_else(|| format!("{shaders}/{name}.wgsl"));
        let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
        (path, text)
    };
    let mut composer = Composer::default().with_capabilities(naga::valid::Capabilities::all());
    for name in LIBRARIES {
        let (path, text) = source(name);
        if let Err(e) = composer.add_composable_module(ComposableModuleDescriptor {
            source: &text,
            file_path: &path,
            shader_defs: defs.clone(),
            ..Default::default()
        }) {
            panic!("{}", e.emit_to_string(&composer));
        }
    }
    for entry in entries {
        let (path, text) = source(&entry);
        let module = composer
            .make_naga_module(NagaModuleDescriptor {
                source: &text,
                file_path: &path,
                shader_defs: defs.clone(),
                ..Default::default()
            })
            .unwrap_or_else(|e| panic!("{}", e.emit_to_string(&composer)));
        let info = naga::valid::Validator::new(
            naga::valid::ValidationFlags::all(),
            naga::valid::Capabilities::all(),
        )
        .validate(&module)
        .unwrap_or_else(|e| panic!("{entry}: {e:?}"));
        let unchecked = naga::proc::BoundsCheckPolicy::Unchecked;
        let options = naga::back::spv::Options {
            lang_version: (1, 6),
            flags: naga::back::spv::WriterFlags::empty(),
            fake_missing_bindings: true,
            binding_map: BTreeMap::default(),
            capabilities: None,
            bounds_check_policies: naga::proc::BoundsCheckPolicies {
                index: unchecked,
                buffer: unchecked,
                image_load: unchecked,
                binding_array: unchecked,
            },
            zero_initialize_workgroup_memory: naga::back::spv::ZeroInitializeWorkgroupMemoryMode::Native,
            force_loop_bounding: false,
            ray_query_initialization_tracking: false,
            use_storage_input_output_16: false,
            debug_info: None,
            task_dispatch_limits: None,
            mesh_shader_primitive_indices_clamp: false,
        };
        for ep in &module.entry_points {
            if ep.stage != naga::ShaderStage::Compute {
                continue;
            }
            let pipeline = naga::back::spv::PipelineOptions {
                shader_stage: naga::ShaderStage::Compute,
                entry_point: ep.name.clone(),
            };
            let words = naga::back::spv::write_vec(&module, &info, &options, Some(&pipeline))
                .unwrap_or_else(|e| panic!("{entry}/{}: {e:?}", ep.name));
            let file = format!("{out}/{}_{tag}.spv", ep.name);
            std::fs::write(&file, words.iter().flat_map(|w| w.to_le_bytes()).collect::<Vec<u8>>())
                .unwrap();
            println!("{file}");
        }
    }
}

/// What the pipeline layout needs from one SPIR-V module.
#[derive(Default)]
struct Reflection {
    entries: Vec<String>,
    bindings: BTreeMap<(u32, u32), vk::DescriptorType>,
    push_constants: bool,
}

fn reflect(words: &[u32]) -> Reflection {
    let mut r = Reflection::default();
    let mut set: HashMap<u32, u32> = HashMap::new();
    let mut binding: HashMap<u32, u32> = HashMap::new();
    let mut block: HashMap<u32, bool> = HashMap::new(); // struct id -> is BufferBlock
    let mut pointers: HashMap<u32, (u32, u32)> = HashMap::new(); // ptr id -> (storage class, pointee)
    let mut images: HashMap<u32, u32> = HashMap::new(); // image id -> sampled
    let mut samplers = Vec::new();
    let mut sampled_images = Vec::new();
    let mut arrays: HashMap<u32, u32> = HashMap::new(); // array id -> element
    let mut variables = Vec::new(); // (ptr type, id, storage class)
    let mut at = 5;
    while at < words.len() {
        let count = (words[at] >> 16) as usize;
        let op = words[at] & 0xffff;
        let w = &words[at..at + count];
        match op {
            15 if w[1] == 5 => {
                let bytes: Vec<u8> = w[3..].iter().flat_map(|x| x.to_le_bytes()).collect();
                let end = bytes.iter().position(|&b| b == 0).unwrap();
                r.entries.push(String::from_utf8_lossy(&bytes[..end]).into_owned());
            }
            71 => match w[2] {
                33 => {
                    binding.insert(w[1], w[3]);
                }
                34 => {
                    set.insert(w[1], w[3]);
                }
                2 => {
                    block.insert(w[1], false);
                }
                3 => {
                    block.insert(w[1], true);
                }
                _ => {}
            },
            32 => {
                pointers.insert(w[1], (w[2], w[3]));
            }
            25 => {
                images.insert(w[1], w[7]);
            }
            26 => samplers.push(w[1]),
            27 => sampled_images.push(w[1]),
            28 | 29 => {
                arrays.insert(w[1], w[2]);
            }
            59 => variables.push((w[1], w[2], w[3])),
            _ => {}
        }
        at += count;
    }
    for (ptr, id, class) in variables {
        if class == 9 {
            r.push_constants = true;
        }
        let (Some(&s), Some(&b)) = (set.get(&id), binding.get(&id)) else {
            continue;
        };
        let mut pointee = pointers[&ptr].1;
        while let Some(&e) = arrays.get(&pointee) {
            pointee = e;
        }
        let ty = match class {
            12 => vk::DescriptorType::STORAGE_BUFFER,
            2 => {
                if block.get(&pointee) == Some(&true) {
                    vk::DescriptorType::STORAGE_BUFFER
                } else {
                    vk::DescriptorType::UNIFORM_BUFFER
                }
            }
            0 => {
                if let Some(&sampled) = images.get(&pointee) {
                    if sampled == 2 {
                        vk::DescriptorType::STORAGE_IMAGE
                    } else {
                        vk::DescriptorType::SAMPLED_IMAGE
                    }
                } else if samplers.contains(&pointee) {
                    vk::DescriptorType::SAMPLER
                } else if sampled_images.contains(&pointee) {
                    vk::DescriptorType::COMBINED_IMAGE_SAMPLER
                } else {
                    panic!("binding {s}.{b}: unknown resource type");
                }
            }
            c => panic!("binding {s}.{b}: storage class {c}"),
        };
        r.bindings.entry((s, b)).or_insert(ty);
    }
    r
}

fn stats(args: &[String]) {
    let mut ir_dir = None;
    let mut files = Vec::new();
    let mut i = 0;
    while i < args.len() {
        if args[i] == "--ir" {
            i += 1;
            ir_dir = Some(args[i].clone());
        } else {
            files.push(args[i].clone());
        }
        i += 1;
    }
    unsafe {
        let entry = ash::Entry::load().expect("Vulkan loader");
        let app = vk::ApplicationInfo::default().api_version(vk::API_VERSION_1_3);
        let instance = entry
            .create_instance(&vk::InstanceCreateInfo::default().application_info(&app), None)
            .unwrap();
        let devices = instance.enumerate_physical_devices().unwrap();
        let pd = *devices
            .iter()
            .max_by_key(|&&d| {
                let p = instance.get_physical_device_properties(d);
                p.device_type == vk::PhysicalDeviceType::DISCRETE_GPU
            })
            .unwrap();
        let props = instance.get_physical_device_properties(pd);
        println!(
            "device: {} (driver {:#x})",
            props.device_name_as_c_str().unwrap().to_string_lossy(),
            props.driver_version
        );
        let ext_name = ash::khr::pipeline_executable_properties::NAME;
        let has = instance
            .enumerate_device_extension_properties(pd)
            .unwrap()
            .iter()
            .any(|e| e.extension_name_as_c_str().unwrap() == ext_name);
        if !has {
            println!("no {}: pipelines are created without statistics", ext_name.to_string_lossy());
        }
        let mut f11 = vk::PhysicalDeviceVulkan11Features::default();
        let mut f12 = vk::PhysicalDeviceVulkan12Features::default();
        let mut f13 = vk::PhysicalDeviceVulkan13Features::default();
        let mut fexe = vk::PhysicalDevicePipelineExecutablePropertiesFeaturesKHR::default();
        let mut f2 = vk::PhysicalDeviceFeatures2::default()
            .push_next(&mut f11)
            .push_next(&mut f12)
            .push_next(&mut f13);
        if has {
            f2 = f2.push_next(&mut fexe);
        }
        instance.get_physical_device_features2(pd, &mut f2);
        let family = instance
            .get_physical_device_queue_family_properties(pd)
            .iter()
            .position(|q| q.queue_flags.contains(vk::QueueFlags::COMPUTE))
            .unwrap() as u32;
        let priorities = [1.0];
        let queues = [vk::DeviceQueueCreateInfo::default()
            .queue_family_index(family)
            .queue_priorities(&priorities)];
        let extensions: Vec<*const std::ffi::c_char> = if has { vec![ext_name.as_ptr()] } else { vec![] };
        let device = instance
            .create_device(
                pd,
                &vk::DeviceCreateInfo::default()
                    .queue_create_infos(&queues)
                    .enabled_extension_names(&extensions)
                    .push_next(&mut f2),
                None,
            )
            .unwrap();
        let exe = ash::khr::pipeline_executable_properties::Device::new(&instance, &device);
        for file in &files {
            let bytes = std::fs::read(file).unwrap();
            let words: Vec<u32> = bytes
                .chunks_exact(4)
                .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect();
            let r = reflect(&words);
            let module = device
                .create_shader_module(&vk::ShaderModuleCreateInfo::default().code(&words), None)
                .unwrap();
            let max_set = r.bindings.keys().map(|k| k.0).max().unwrap_or(0);
            let layouts: Vec<vk::DescriptorSetLayout> = (0..=max_set)
                .map(|s| {
                    let b: Vec<vk::DescriptorSetLayoutBinding> = r
                        .bindings
                        .iter()
                        .filter(|(k, _)| k.0 == s)
                        .map(|(k, &t)| {
                            vk::DescriptorSetLayoutBinding::default()
                                .binding(k.1)
                                .descriptor_type(t)
                                .descriptor_count(1)
                                .stage_flags(vk::ShaderStageFlags::COMPUTE)
                        })
                        .collect();
                    device
                        .create_descriptor_set_layout(
                            &vk::DescriptorSetLayoutCreateInfo::default().bindings(&b),
                            None,
                        )
                        .unwrap()
                })
                .collect();
            let ranges = [vk::PushConstantRange::default()
                .stage_flags(vk::ShaderStageFlags::COMPUTE)
                .size(128)];
            let mut li = vk::PipelineLayoutCreateInfo::default().set_layouts(&layouts);
            if r.push_constants {
                li = li.push_constant_ranges(&ranges);
            }
            let layout = device.create_pipeline_layout(&li, None).unwrap();
            for name in &r.entries {
                let cname = CString::new(name.as_str()).unwrap();
                let info = vk::ComputePipelineCreateInfo::default()
                    .flags(if has {
                        vk::PipelineCreateFlags::CAPTURE_STATISTICS_KHR
                            | vk::PipelineCreateFlags::CAPTURE_INTERNAL_REPRESENTATIONS_KHR
                    } else {
                        vk::PipelineCreateFlags::empty()
                    })
                    .stage(
                        vk::PipelineShaderStageCreateInfo::default()
                            .stage(vk::ShaderStageFlags::COMPUTE)
                            .module(module)
                            .name(&cname),
                    )
                    .layout(layout);
                let pipeline = match device.create_compute_pipelines(vk::PipelineCache::null(), &[info], None) {
                    Ok(p) => p[0],
                    Err((_, e)) => {
                        println!("{file} {name}: pipeline creation failed: {e:?}");
                        continue;
                    }
                };
                if !has {
                    println!("{file} {name}: created");
                    device.destroy_pipeline(pipeline, None);
                    continue;
                }
                let executables = exe
                    .get_pipeline_executable_properties(&vk::PipelineInfoKHR::default().pipeline(pipeline))
                    .unwrap();
                for (index, _) in executables.iter().enumerate() {
                    let ei = vk::PipelineExecutableInfoKHR::default()
                        .pipeline(pipeline)
                        .executable_index(index as u32);
                    let stats = exe.get_pipeline_executable_statistics(&ei).unwrap();
                    let mut line = format!("{file} {name}:");
                    for s in &stats {
                        let v = match s.format {
                            vk::PipelineExecutableStatisticFormatKHR::BOOL32 => format!("{}", s.value.b32),
                            vk::PipelineExecutableStatisticFormatKHR::INT64 => format!("{}", s.value.i64),
                            vk::PipelineExecutableStatisticFormatKHR::UINT64 => format!("{}", s.value.u64),
                            _ => format!("{}", s.value.f64),
                        };
                        line += &format!(" [{} = {v}]", s.name_as_c_str().unwrap().to_string_lossy());
                    }
                    println!("{line}");
                    if let Some(dir) = &ir_dir {
                        let mut reps = exe.get_pipeline_executable_internal_representations(&ei).unwrap_or_default();
                        let mut buffers: Vec<Vec<u8>> = reps.iter().map(|r| vec![0u8; r.data_size]).collect();
                        for (r, b) in reps.iter_mut().zip(buffers.iter_mut()) {
                            r.p_data = b.as_mut_ptr().cast();
                        }
                        let mut count = reps.len() as u32;
                        let _ = (exe.fp().get_pipeline_executable_internal_representations_khr)(
                            device.handle(),
                            &ei,
                            &mut count,
                            reps.as_mut_ptr(),
                        );
                        for (k, (r, b)) in reps.iter().zip(&buffers).enumerate() {
                            let stem = std::path::Path::new(file).file_stem().unwrap().to_string_lossy().into_owned();
                            let out = format!("{dir}/{stem}_{name}_{k}.txt");
                            std::fs::write(&out, b).unwrap();
                            println!(
                                "  ir {k}: {} ({} bytes, text {}) -> {out}",
                                r.name_as_c_str().unwrap().to_string_lossy(),
                                r.data_size,
                                r.is_text
                            );
                        }
                    }
                }
                device.destroy_pipeline(pipeline, None);
            }
        }
    }
}
