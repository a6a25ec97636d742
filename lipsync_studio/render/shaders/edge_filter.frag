#version 330 core
// Edge smoothing of a single-sample picture, after the first steps of FXAA (T. Lottes, 2009):
// a pixel whose four neighbours span a large luma range lies on an edge; it is blended with
// its two neighbours across the edge (the direction with the larger second difference), by
// how strong the edge is. Stair steps of silhouettes and lip contours lose their hard corners.
// Kept to five fetches and no search along the edge on purpose: llvmpipe runs every branch
// of a shader for every pixel, and a full FXAA pass cost more than 4x MSAA itself.
uniform sampler2D u_image;   // the rendered picture, display sRGB

out vec4 f_color;

const float EDGE_MIN = 0.04;        // luma contrast below this is never an edge
const float EDGE_RELATIVE = 0.125;  // ... nor below this share of the local maximum
const float MAX_BLEND = 0.5;        // weight of the two neighbours together on the strongest edge

float luma(vec3 c) {
    return dot(c, vec3(0.299, 0.587, 0.114));
}

void main() {
    // Neighbours outside the picture are its edge pixels repeated (a filtered region may
    // touch the picture's border).
    ivec2 p = ivec2(gl_FragCoord.xy);
    ivec2 last = textureSize(u_image, 0) - 1;
    vec3 c = texelFetch(u_image, p, 0).rgb;
    vec3 n = texelFetch(u_image, ivec2(p.x, min(p.y + 1, last.y)), 0).rgb;
    vec3 s = texelFetch(u_image, ivec2(p.x, max(p.y - 1, 0)), 0).rgb;
    vec3 e = texelFetch(u_image, ivec2(min(p.x + 1, last.x), p.y), 0).rgb;
    vec3 w = texelFetch(u_image, ivec2(max(p.x - 1, 0), p.y), 0).rgb;
    float l_c = luma(c);
    float l_n = luma(n);
    float l_s = luma(s);
    float l_e = luma(e);
    float l_w = luma(w);
    float hi = max(l_c, max(max(l_n, l_s), max(l_e, l_w)));
    float lo = min(l_c, min(min(l_n, l_s), min(l_e, l_w)));
    float threshold = max(EDGE_MIN, EDGE_RELATIVE * hi);
    // 0 below the threshold, rising to 1 at four times it: weak edges are left nearly alone.
    float strength = clamp((hi - lo - threshold) / (3.0 * threshold), 0.0, 1.0);
    // An edge running along the rows has a large second difference across them (north-south).
    bool along_rows = abs(l_n + l_s - 2.0 * l_c) >= abs(l_e + l_w - 2.0 * l_c);
    vec3 across = along_rows ? 0.5 * (n + s) : 0.5 * (e + w);
    f_color = vec4(mix(c, across, MAX_BLEND * strength), 1.0);
}
