//! OpenGL drawing of the two meshes inside egui (a glow paint callback per view): lit,
//! smooth-shaded triangles with per-vertex colours, an optional wireframe on top, depth-tested
//! against the view's own cleared depth.
//!
//! The UI thread fills a [`ViewBuffers`] per view; the callback uploads what changed (by
//! topology id and data version) and draws. Works on OpenGL ≥ 3.1 and OpenGL ES 3 (Mesa's
//! llvmpipe under Xvfb included).

use std::sync::{Arc, Mutex};

use eframe::egui;
use eframe::glow::{self, HasContext as _};

use crate::scene::Topology;

/// What one view draws: shared between the UI (writer) and the paint callback (reader).
#[derive(Debug, Default)]
pub struct ViewBuffers {
    pub topology: Option<Arc<Topology>>,
    /// Bumped whenever positions, normals or colours change.
    pub version: u64,
    pub positions: Vec<[f32; 3]>,
    pub normals: Vec<[f32; 3]>,
    /// Linear colours ([`crate::shading::to_linear`]).
    pub colors: Vec<[f32; 3]>,
}

pub type SharedBuffers = Arc<Mutex<ViewBuffers>>;

/// Per-draw settings.
#[derive(Debug, Clone, Copy)]
pub struct DrawParams {
    /// Column-major projection × view.
    pub view_proj: [f32; 16],
    /// Column-major view matrix (lighting is in view space).
    pub view: [f32; 16],
    pub wireframe: bool,
    /// Vertical gradient behind the mesh (top, bottom), sRGB in [0, 1].
    pub background: ([f32; 3], [f32; 3]),
}

struct GpuMesh {
    vao: glow::VertexArray,
    positions: glow::Buffer,
    normals: glow::Buffer,
    colors: glow::Buffer,
    triangles: glow::Buffer,
    edges: glow::Buffer,
    triangle_indices: i32,
    edge_indices: i32,
    vertex_count: usize,
    topology_id: u64,
    version: u64,
}

/// The shader program and one GPU mesh per view.
pub struct MeshRenderer {
    program: glow::Program,
    u_view_proj: Option<glow::UniformLocation>,
    u_view: Option<glow::UniformLocation>,
    u_flat: Option<glow::UniformLocation>,
    meshes: Vec<Option<GpuMesh>>,
    bg_program: glow::Program,
    bg_vao: glow::VertexArray,
    bg_vbo: glow::Buffer,
    u_top: Option<glow::UniformLocation>,
    u_bottom: Option<glow::UniformLocation>,
}

const VERTEX: &str = r#"
uniform mat4 u_view_proj;
uniform mat4 u_view;
I vec3 a_pos;
I vec3 a_nrm;
I vec3 a_col;
O vec3 v_nrm;
O vec3 v_pos;
O vec3 v_col;
void main() {
    gl_Position = u_view_proj * vec4(a_pos, 1.0);
    v_nrm = mat3(u_view) * a_nrm;
    v_pos = (u_view * vec4(a_pos, 1.0)).xyz;
    v_col = a_col;
}
"#;

const FRAGMENT: &str = r#"
uniform vec4 u_flat;
I vec3 v_nrm;
I vec3 v_pos;
I vec3 v_col;
#if NEW_SHADER_INTERFACE
out vec4 f_color;
#define FRAG_COLOR f_color
#else
#define FRAG_COLOR gl_FragColor
#endif
void main() {
    if (u_flat.a > 0.0) {
        FRAG_COLOR = u_flat;
        return;
    }
    vec3 n = normalize(v_nrm);
    float back = 1.0;
    if (!gl_FrontFacing) { n = -n; back = 0.55; }
    vec3 v = normalize(-v_pos);
    // v_col is linear already (converted on the CPU); no pow() here: cheap on software GL.
    vec3 key = normalize(vec3(-0.45, 0.6, 0.75));
    vec3 fill = normalize(vec3(0.7, -0.1, 0.55));
    float ndv = 1.0 - max(dot(n, v), 0.0);
    float rim = ndv * ndv * ndv;
    float s = max(dot(n, normalize(key + v)), 0.0);
    float s2 = s * s;
    float s4 = s2 * s2;
    float s16 = s4 * s4 * s4 * s4;
    float spec = s16 * s16 * s16;
    vec3 lit = v_col * (0.16 + 0.78 * max(dot(n, key), 0.0) + 0.28 * max(dot(n, fill), 0.0))
        + vec3(0.22) * spec
        + vec3(0.10, 0.11, 0.13) * rim;
    // Gamma 2 (close to sRGB's 2.2): a square root instead of pow().
    FRAG_COLOR = vec4(sqrt(max(lit * back, vec3(0.0))), 1.0);
}
"#;

/// The view's background: a quad over the viewport, no blending (cheap on software GL).
const BG_VERTEX: &str = r#"
I vec2 a_xy;
O float v_t;
void main() {
    gl_Position = vec4(a_xy, 0.0, 1.0);
    v_t = 0.5 * (a_xy.y + 1.0);
}
"#;

const BG_FRAGMENT: &str = r#"
uniform vec3 u_top;
uniform vec3 u_bottom;
I float v_t;
#if NEW_SHADER_INTERFACE
out vec4 f_color;
#define FRAG_COLOR f_color
#else
#define FRAG_COLOR gl_FragColor
#endif
void main() {
    FRAG_COLOR = vec4(mix(u_bottom, u_top, v_t), 1.0);
}
"#;

fn header(version: eframe::egui_glow::ShaderVersion, fragment: bool) -> String {
    let new = version.is_new_shader_interface();
    let io = match (new, fragment) {
        (true, false) => "#define I in\n#define O out\n",
        (true, true) => "#define I in\n",
        (false, false) => "#define I attribute\n#define O varying\n",
        (false, true) => "#define I varying\n",
    };
    format!(
        "{}#define NEW_SHADER_INTERFACE {}\n#ifdef GL_ES\nprecision highp float;\n#endif\n{io}",
        version.version_declaration(),
        u8::from(new)
    )
}

unsafe fn compile(gl: &glow::Context, kind: u32, source: &str) -> Result<glow::Shader, String> {
    unsafe {
        let shader = gl.create_shader(kind)?;
        gl.shader_source(shader, source);
        gl.compile_shader(shader);
        if gl.get_shader_compile_status(shader) {
            Ok(shader)
        } else {
            let log = gl.get_shader_info_log(shader);
            gl.delete_shader(shader);
            Err(format!("shader compile error: {log}"))
        }
    }
}

unsafe fn link(
    gl: &glow::Context,
    version: eframe::egui_glow::ShaderVersion,
    vertex: &str,
    fragment: &str,
    attributes: &[&str],
) -> Result<glow::Program, String> {
    unsafe {
        let vs = compile(
            gl,
            glow::VERTEX_SHADER,
            &format!("{}{vertex}", header(version, false)),
        )?;
        let fs = compile(
            gl,
            glow::FRAGMENT_SHADER,
            &format!("{}{fragment}", header(version, true)),
        )?;
        let program = gl.create_program()?;
        gl.attach_shader(program, vs);
        gl.attach_shader(program, fs);
        for (i, name) in attributes.iter().enumerate() {
            gl.bind_attrib_location(program, i as u32, name);
        }
        gl.link_program(program);
        gl.detach_shader(program, vs);
        gl.detach_shader(program, fs);
        gl.delete_shader(vs);
        gl.delete_shader(fs);
        if gl.get_program_link_status(program) {
            Ok(program)
        } else {
            let log = gl.get_program_info_log(program);
            gl.delete_program(program);
            Err(format!("shader link error: {log}"))
        }
    }
}

fn as_bytes<T: bytemuck::Pod>(data: &[T]) -> &[u8] {
    bytemuck::cast_slice(data)
}

impl MeshRenderer {
    /// Compiles the programs for the context's GLSL version.
    pub fn new(gl: &glow::Context) -> Result<MeshRenderer, String> {
        let version = eframe::egui_glow::ShaderVersion::get(gl);
        unsafe {
            let program = link(gl, version, VERTEX, FRAGMENT, &["a_pos", "a_nrm", "a_col"])?;
            let bg_program = link(gl, version, BG_VERTEX, BG_FRAGMENT, &["a_xy"])?;
            let bg_vao = gl.create_vertex_array()?;
            gl.bind_vertex_array(Some(bg_vao));
            let bg_vbo = gl.create_buffer()?;
            gl.bind_buffer(glow::ARRAY_BUFFER, Some(bg_vbo));
            let quad: [[f32; 2]; 4] = [[-1.0, -1.0], [1.0, -1.0], [-1.0, 1.0], [1.0, 1.0]];
            gl.buffer_data_u8_slice(glow::ARRAY_BUFFER, as_bytes(&quad), glow::STATIC_DRAW);
            gl.enable_vertex_attrib_array(0);
            gl.vertex_attrib_pointer_f32(0, 2, glow::FLOAT, false, 8, 0);
            gl.bind_vertex_array(None);
            Ok(MeshRenderer {
                u_view_proj: gl.get_uniform_location(program, "u_view_proj"),
                u_view: gl.get_uniform_location(program, "u_view"),
                u_flat: gl.get_uniform_location(program, "u_flat"),
                program,
                meshes: Vec::new(),
                u_top: gl.get_uniform_location(bg_program, "u_top"),
                u_bottom: gl.get_uniform_location(bg_program, "u_bottom"),
                bg_program,
                bg_vao,
                bg_vbo,
            })
        }
    }

    /// Uploads what changed in `buffers` to slot `slot` and draws it into the callback's
    /// viewport (set by egui), clipped to its clip rectangle.
    pub fn paint(
        &mut self,
        gl: &glow::Context,
        slot: usize,
        buffers: &ViewBuffers,
        params: &DrawParams,
        info: &egui::PaintCallbackInfo,
    ) -> Result<(), String> {
        unsafe {
            let clip = info.clip_rect_in_pixels();
            gl.enable(glow::SCISSOR_TEST);
            gl.scissor(
                clip.left_px,
                clip.from_bottom_px,
                clip.width_px,
                clip.height_px,
            );
            gl.disable(glow::BLEND);
            gl.disable(glow::DEPTH_TEST);
            gl.disable(glow::CULL_FACE);
            gl.use_program(Some(self.bg_program));
            let (top, bottom) = params.background;
            gl.uniform_3_f32(self.u_top.as_ref(), top[0], top[1], top[2]);
            gl.uniform_3_f32(self.u_bottom.as_ref(), bottom[0], bottom[1], bottom[2]);
            gl.bind_vertex_array(Some(self.bg_vao));
            gl.draw_arrays(glow::TRIANGLE_STRIP, 0, 4);
            gl.bind_vertex_array(None);
        }
        let Some(topology) = &buffers.topology else {
            return Ok(());
        };
        let n = buffers.positions.len();
        if n == 0 || buffers.normals.len() != n || buffers.colors.len() != n {
            return Ok(());
        }
        if self.meshes.len() <= slot {
            self.meshes.resize_with(slot + 1, || None);
        }
        unsafe {
            if self.meshes[slot].is_none() {
                self.meshes[slot] = Some(create_mesh(gl)?);
            }
            let mesh = self.meshes[slot].as_mut().expect("created above");
            gl.bind_vertex_array(Some(mesh.vao));
            if mesh.topology_id != topology.id {
                gl.bind_buffer(glow::ELEMENT_ARRAY_BUFFER, Some(mesh.triangles));
                gl.buffer_data_u8_slice(
                    glow::ELEMENT_ARRAY_BUFFER,
                    as_bytes(&topology.triangles),
                    glow::STATIC_DRAW,
                );
                gl.bind_buffer(glow::ELEMENT_ARRAY_BUFFER, Some(mesh.edges));
                gl.buffer_data_u8_slice(
                    glow::ELEMENT_ARRAY_BUFFER,
                    as_bytes(&topology.edges),
                    glow::STATIC_DRAW,
                );
                mesh.triangle_indices = (topology.triangles.len() * 3) as i32;
                mesh.edge_indices = (topology.edges.len() * 2) as i32;
                mesh.topology_id = topology.id;
                mesh.version = u64::MAX;
            }
            if mesh.version != buffers.version || mesh.vertex_count != n {
                for (buffer, data) in [
                    (mesh.positions, &buffers.positions),
                    (mesh.normals, &buffers.normals),
                    (mesh.colors, &buffers.colors),
                ] {
                    gl.bind_buffer(glow::ARRAY_BUFFER, Some(buffer));
                    gl.buffer_data_u8_slice(glow::ARRAY_BUFFER, as_bytes(data), glow::STREAM_DRAW);
                }
                mesh.version = buffers.version;
                mesh.vertex_count = n;
            }
            // Indices past the vertices would read out of bounds: skip such a frame.
            if topology.needs_vertices > n {
                gl.bind_vertex_array(None);
                return Ok(());
            }

            gl.enable(glow::DEPTH_TEST);
            gl.depth_func(glow::LEQUAL);
            gl.depth_mask(true);
            gl.clear_depth_f32(1.0);
            gl.clear(glow::DEPTH_BUFFER_BIT);
            gl.disable(glow::BLEND);
            gl.disable(glow::CULL_FACE);

            gl.use_program(Some(self.program));
            gl.uniform_matrix_4_f32_slice(self.u_view_proj.as_ref(), false, &params.view_proj);
            gl.uniform_matrix_4_f32_slice(self.u_view.as_ref(), false, &params.view);
            gl.uniform_4_f32(self.u_flat.as_ref(), 0.0, 0.0, 0.0, 0.0);
            if params.wireframe {
                gl.enable(glow::POLYGON_OFFSET_FILL);
                gl.polygon_offset(1.0, 1.0);
            }
            gl.bind_buffer(glow::ELEMENT_ARRAY_BUFFER, Some(mesh.triangles));
            gl.draw_elements(
                glow::TRIANGLES,
                mesh.triangle_indices,
                glow::UNSIGNED_INT,
                0,
            );
            if params.wireframe {
                gl.disable(glow::POLYGON_OFFSET_FILL);
                gl.enable(glow::BLEND);
                gl.blend_func(glow::SRC_ALPHA, glow::ONE_MINUS_SRC_ALPHA);
                gl.depth_mask(false);
                gl.color_mask(true, true, true, false);
                gl.uniform_4_f32(self.u_flat.as_ref(), 0.04, 0.05, 0.08, 0.45);
                gl.bind_buffer(glow::ELEMENT_ARRAY_BUFFER, Some(mesh.edges));
                gl.draw_elements(glow::LINES, mesh.edge_indices, glow::UNSIGNED_INT, 0);
                gl.depth_mask(true);
                gl.color_mask(true, true, true, true);
                gl.disable(glow::BLEND);
            }
            gl.disable(glow::DEPTH_TEST);
            gl.bind_vertex_array(None);
        }
        Ok(())
    }

    /// Frees the GPU objects (on exit).
    pub fn destroy(&mut self, gl: &glow::Context) {
        unsafe {
            for mesh in self.meshes.drain(..).flatten() {
                gl.delete_vertex_array(mesh.vao);
                for b in [
                    mesh.positions,
                    mesh.normals,
                    mesh.colors,
                    mesh.triangles,
                    mesh.edges,
                ] {
                    gl.delete_buffer(b);
                }
            }
            gl.delete_program(self.program);
            gl.delete_program(self.bg_program);
            gl.delete_vertex_array(self.bg_vao);
            gl.delete_buffer(self.bg_vbo);
        }
    }
}

unsafe fn create_mesh(gl: &glow::Context) -> Result<GpuMesh, String> {
    unsafe {
        let vao = gl.create_vertex_array()?;
        gl.bind_vertex_array(Some(vao));
        let attr = |index: u32| -> Result<glow::Buffer, String> {
            let buffer = gl.create_buffer()?;
            gl.bind_buffer(glow::ARRAY_BUFFER, Some(buffer));
            gl.enable_vertex_attrib_array(index);
            gl.vertex_attrib_pointer_f32(index, 3, glow::FLOAT, false, 12, 0);
            Ok(buffer)
        };
        let positions = attr(0)?;
        let normals = attr(1)?;
        let colors = attr(2)?;
        let triangles = gl.create_buffer()?;
        let edges = gl.create_buffer()?;
        gl.bind_vertex_array(None);
        Ok(GpuMesh {
            vao,
            positions,
            normals,
            colors,
            triangles,
            edges,
            triangle_indices: 0,
            edge_indices: 0,
            vertex_count: 0,
            topology_id: 0,
            version: u64::MAX,
        })
    }
}
