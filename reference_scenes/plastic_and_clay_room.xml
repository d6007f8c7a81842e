<?xml version="1.0" encoding="utf-8"?>
<!-- The default scene (`phongval validate` with no scene): a rough plastic sphere and a clay sphere in a closed
     diffuse room under a point light, path traced with interreflection, at a measurement-grade 2048 spp.
     It shows the three departures in one image: the clay's direct light is Phong-exact, the room's interreflection
     is what ambient must stand for, and the plastic's GGX lobe is what (V.R)^n must stand for. -->
<scene version="3.0.0">
    <integrator type="path">
        <integer name="max_depth" value="6"/>
    </integrator>
    <sensor type="perspective">
        <float name="fov" value="65"/>
        <transform name="to_world">
            <lookat origin="0, 2, 2.9" target="0, 0.9, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="2048"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="320"/>
            <integer name="height" value="240"/>
            <rfilter type="box"/>
        </film>
    </sensor>
    <bsdf type="twosided" id="walls">
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.6, 0.6, 0.6"/>
        </bsdf>
    </bsdf>
    <shape type="cube" id="room">
        <transform name="to_world">
            <scale x="3" y="2" z="3"/>
            <translate y="2"/>
        </transform>
        <ref id="walls"/>
    </shape>
    <bsdf type="diffuse" id="clay">
        <rgb name="reflectance" value="0.7, 0.5, 0.3"/>
    </bsdf>
    <shape type="sphere" id="clay_ball">
        <point name="center" value="-0.95, 0.7, 0"/>
        <float name="radius" value="0.7"/>
        <ref id="clay"/>
    </shape>
    <bsdf type="roughplastic" id="blue_plastic">
        <string name="distribution" value="ggx"/>
        <float name="alpha" value="0.15"/>
        <rgb name="diffuse_reflectance" value="0.3, 0.4, 0.7"/>
    </bsdf>
    <shape type="sphere" id="plastic_ball">
        <point name="center" value="0.95, 0.7, 0"/>
        <float name="radius" value="0.7"/>
        <ref id="blue_plastic"/>
    </shape>
    <emitter type="point" id="lamp">
        <point name="position" value="0.5, 3.5, 1.5"/>
        <rgb name="intensity" value="20, 20, 20"/>
    </emitter>
</scene>
