// Positions and normals arrive already blended (CPU path): camera transform and lighting.
uniform mat4 u_view;
uniform mat4 u_projection;

in vec3 in_position;
in vec3 in_normal;
in float in_occlusion;
in vec4 in_vertex_data;   // albedo, or an eye's (u, v) (render/shading.py)

void main() {
    vec4 p = u_view * vec4(in_position, 1.0);
    // The view matrix is rigid, so its rotation part transforms normals too. Normals arrive as
    // area-weighted sums, not unit; one whose triangles cancel out faces the camera.
    vec3 n = mat3(u_view) * in_normal;
    n = dot(n, n) > 1e-30 ? normalize(n) : vec3(0.0, 0.0, 1.0);
    shade_vertex(p.xyz, facing_camera(p.xyz, n), in_occlusion, in_vertex_data);
    gl_Position = u_projection * p;
}
