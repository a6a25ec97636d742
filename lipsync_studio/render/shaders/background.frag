#version 330 core
// Vertical gradient (display-referred colours) with a faint vignette to hold the eye centre.
uniform vec3 u_top;
uniform vec3 u_bottom;

in vec2 v_uv;
out vec4 f_color;

void main() {
    vec3 color = mix(u_bottom, u_top, smoothstep(0.0, 1.0, v_uv.y));
    vec2 d = v_uv - vec2(0.5);
    color *= 1.0 - 0.25 * dot(d, d);
    f_color = vec4(color, 1.0);
}
