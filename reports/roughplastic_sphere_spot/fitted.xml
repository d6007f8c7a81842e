<?xml version="1.0" encoding="utf-8"?>
<!-- roughplastic_sphere_spot.xml with fitted materials replaced by phongval_phong (classic): blue_plastic, floor_white -->
<scene version="3.0.0">
    <path value="../../reference_scenes" />
    <integrator type="path">
        <integer name="max_depth" value="2" />
    </integrator>
    <sensor type="perspective">
        <float name="fov" value="40" />
        <transform name="to_world">
            <lookat origin="0, 2.5, 6" target="0, 0.8, 0" up="0, 1, 0" />
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="64" />
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="160" />
            <integer name="height" value="120" />
            <rfilter type="box" />
        </film>
    </sensor>
    <bsdf type="phongval_phong" id="floor_white">
        <rgb name="k_d" value="0.1591552887902904, 0.1591552887900211, 0.15915528858726655" />
        <rgb name="k_s" value="0.0, 0.0, 0.0" />
        <float name="n" value="1.0" />
        <string name="variant" value="classic" />
    </bsdf>
    <shape type="rectangle" id="floor">
        <transform name="to_world">
            <rotate x="1" angle="-90" />
            <scale value="6" />
        </transform>
        <ref id="floor_white" />
    </shape>
    <bsdf type="phongval_phong" id="blue_plastic">
        <rgb name="k_d" value="0.08583863489922292, 0.11473055702384137, 0.20153247877867786" />
        <rgb name="k_s" value="0.15377744768155566, 0.15644156411386634, 0.16422836553820028" />
        <float name="n" value="19.934626623557307" />
        <string name="variant" value="classic" />
    </bsdf>
    <shape type="sphere" id="ball">
        <point name="center" value="0, 1, 0" />
        <float name="radius" value="1" />
        <ref id="blue_plastic" />
    </shape>
    <emitter type="spot" id="spot">
        <transform name="to_world">
            <lookat origin="1, 6, 3" target="0, 0.5, 0" />
        </transform>
        <rgb name="intensity" value="120, 120, 120" />
        <float name="cutoff_angle" value="30" />
        <float name="beam_width" value="20" />
    </emitter>
</scene>
