// Lighting and the display transform are done per vertex (lighting.glsl): only the
// interpolated display colour is written here. The eyes have their own shader (eye.frag).
centroid in vec3 v_color;

out vec4 f_color;

void main() {
    f_color = vec4(v_color, 1.0);
}
