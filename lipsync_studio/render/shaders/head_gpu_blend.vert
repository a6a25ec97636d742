// GPU path: blend the active blendshapes here. Deltas of shape j, vertex v live at texel
// j * u_n_vertices + v of a float texture, wrapped into rows of the texture's width.
#define MAX_ACTIVE 256

uniform mat4 u_view;
uniform mat4 u_projection;
uniform sampler2D u_position_deltas;
uniform sampler2D u_normal_deltas;
uniform int u_n_vertices;
uniform int u_active;
uniform int u_shape[MAX_ACTIVE];
uniform float u_weight[MAX_ACTIVE];

in vec3 in_position;
in vec3 in_normal;
in float in_occlusion;
in vec4 in_vertex_data;   // albedo, or an eye's (u, v) (render/shading.py)

void main() {
    int width = textureSize(u_position_deltas, 0).x;
    vec3 position = in_position;
    vec3 normal = in_normal;
    for (int i = 0; i < u_active; ++i) {
        int texel = u_shape[i] * u_n_vertices + gl_VertexID;
        ivec2 at = ivec2(texel % width, texel / width);
        position += u_weight[i] * texelFetch(u_position_deltas, at, 0).xyz;
        normal += u_weight[i] * texelFetch(u_normal_deltas, at, 0).xyz;
    }
    vec4 p = u_view * vec4(position, 1.0);
    vec3 n = normalize(mat3(u_view) * normal);
    shade_vertex(p.xyz, facing_camera(p.xyz, n), in_occlusion, in_vertex_data);
    gl_Position = u_projection * p;
}
